"""Preview frames (PNG) to an H.264 MP4 with the ffmpeg binary bundled by imageio-ffmpeg."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io.atomic import atomic_path


def _read_rgb(path) -> np.ndarray:
    from PIL import Image

    with Image.open(path) as image:
        return np.asarray(image.convert("RGB"))


def write_mp4(png_paths, out_mp4: str | os.PathLike, fps: float) -> None:
    """Encode ``png_paths`` (all the same size) in order at ``fps`` frames per second, atomically."""
    import imageio_ffmpeg

    png_paths = [Path(p) for p in png_paths]
    if not png_paths:
        raise InputError(f"cannot write {out_mp4}: no preview frames to encode")
    if fps <= 0:
        raise InputError(f"cannot write {out_mp4}: fps must be > 0, got {fps}")
    first = _read_rgb(png_paths[0])
    height, width = first.shape[:2]
    # yuv420p (what players expect) needs even sizes; pad by one black row/column rather than rescale.
    padded = (width + width % 2, height + height % 2)
    with atomic_path(out_mp4, suffix=".mp4", interruptible=True) as tmp:  # an encode can take minutes
        writer = imageio_ffmpeg.write_frames(str(tmp), padded, fps=fps, codec="libx264", pix_fmt_out="yuv420p",
                                             macro_block_size=1, quality=8, ffmpeg_log_level="error")
        writer.send(None)  # start ffmpeg
        try:
            for path in png_paths:
                frame = first if path == png_paths[0] else _read_rgb(path)
                if frame.shape[:2] != (height, width):
                    raise InputError(f"{path} is {frame.shape[1]}x{frame.shape[0]} pixels; the first frame "
                                     f"{png_paths[0]} is {width}x{height}; all frames must match")
                writer.send(np.ascontiguousarray(np.pad(frame, ((0, padded[1] - height), (0, padded[0] - width), (0, 0)))))
        finally:
            writer.close()
