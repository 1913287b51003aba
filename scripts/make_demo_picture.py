"""Composes the README picture docs/img/demo.png from a demo run's previews: frames 0, 3, 6 and 60
(t = 0, 0.1, 0.2 and 2 s) in a 2 x 2 grid, each at half size.

    rheompm run && python3 scripts/make_demo_picture.py rheompm-demo
"""
from __future__ import annotations

import argparse
from pathlib import Path

from PIL import Image

ROOT = Path(__file__).resolve().parents[1]
FRAMES = (0, 3, 6, 60)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path, help="output directory of the demo run")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "img" / "demo.png")
    args = parser.parse_args()
    tiles = [Image.open(args.run_dir / "preview" / f"frame_{f:05d}.png").convert("RGB") for f in FRAMES]
    width, height = tiles[0].size[0] // 2, tiles[0].size[1] // 2
    picture = Image.new("RGB", (2 * width, 2 * height))
    for k, tile in enumerate(tiles):
        picture.paste(tile.resize((width, height), Image.LANCZOS), ((k % 2) * width, (k // 2) * height))
    picture.save(args.out, optimize=True)


if __name__ == "__main__":
    main()
