"""Writes stamp_mpm.obj, the stamp of scenes/stamping_bunny.toml (the paper presses a "SIGGRAPH" label):
the letters M P M in a 5 x 7 pixel font, each run of pixels a box, 0.6 m wide, 0.1 m thick, lying in
the x-z plane (readable from above, +x to the right, -z up the letters), its face at y = 0 pointing
down. The boxes overlap where runs meet and are not merged: the winding number of overlapping closed
pieces is >= 1 wherever any piece is, so the mesh collider is their union (docs/colliders.md).

Run from anywhere: python3 scenes/meshes/make_stamp.py
"""
from pathlib import Path

import trimesh

GLYPHS = {
    "M": ["X...X", "XX.XX", "X.X.X", "X.X.X", "X...X", "X...X", "X...X"],
    "P": ["XXXX.", "X...X", "X...X", "XXXX.", "X....", "X....", "X...."],
}
TEXT = "MPM"
PIXEL = 0.6 / (len(TEXT) * 6 - 1)  # m; letters 5 pixels wide, 1 apart
THICKNESS = 0.1  # m
OVERLAP = 0.02 * PIXEL  # neighbouring runs overlap a little, so the union has no cracks


def stamp() -> trimesh.Trimesh:
    boxes = []
    for letter_index, letter in enumerate(TEXT):
        for row, line in enumerate(GLYPHS[letter]):
            column = 0
            while column < len(line):
                if line[column] != "X":
                    column += 1
                    continue
                start = column
                while column < len(line) and line[column] == "X":
                    column += 1
                x0 = (6 * letter_index + start) * PIXEL
                width = (column - start) * PIXEL
                box = trimesh.creation.box(extents=[width + OVERLAP, THICKNESS, PIXEL + OVERLAP])
                box.apply_translation([x0 + width / 2, THICKNESS / 2, (row + 0.5) * PIXEL])
                boxes.append(box)
        # vertical strokes: each pixel column's runs down the rows, so letters are connected
        glyph = GLYPHS[letter]
        for column in range(5):
            row = 0
            while row < 7:
                if glyph[row][column] != "X":
                    row += 1
                    continue
                start = row
                while row < 7 and glyph[row][column] == "X":
                    row += 1
                if row - start > 1:
                    x = (6 * letter_index + column + 0.5) * PIXEL
                    box = trimesh.creation.box(extents=[PIXEL + OVERLAP, THICKNESS, (row - start) * PIXEL + OVERLAP])
                    box.apply_translation([x, THICKNESS / 2, (start + row) / 2 * PIXEL])
                    boxes.append(box)
    return trimesh.util.concatenate(boxes)


if __name__ == "__main__":
    out = Path(__file__).resolve().parent / "stamp_mpm.obj"
    stamp().export(out)
    print(f"wrote {out}")
