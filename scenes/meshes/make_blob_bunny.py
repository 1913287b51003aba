"""Writes blob_bunny.obj, the stand-in for the Stanford bunny in scenes/bunny_impact.toml (the project
cannot ship the bunny): body, head, ears, tail and feet as overlapping closed ellipsoids, ~1 m long,
y up, facing +x. The parts are not merged: the winding number of overlapping closed pieces is >= 1
wherever any piece is, so the mesh body fills their union (docs/geometry.md).

Run from anywhere: python3 scenes/meshes/make_blob_bunny.py
"""
from pathlib import Path

import numpy as np
import trimesh

# (centre, radii, rotation about z in degrees) of each ellipsoid, in metres.
PARTS = [
    ((0.00, 0.30, 0.00), (0.42, 0.30, 0.30), 10),   # body, rump slightly raised
    ((0.36, 0.56, 0.00), (0.19, 0.17, 0.17), 0),    # head
    ((0.30, 0.84, 0.07), (0.05, 0.20, 0.08), 20),   # ears, leaning back
    ((0.30, 0.84, -0.07), (0.05, 0.20, 0.08), 20),
    ((-0.43, 0.36, 0.00), (0.09, 0.09, 0.09), 0),   # tail
    ((0.22, 0.07, 0.14), (0.15, 0.07, 0.08), 0),    # front feet
    ((0.22, 0.07, -0.14), (0.15, 0.07, 0.08), 0),
]


def blob_bunny() -> trimesh.Trimesh:
    parts = []
    for centre, radii, degrees in PARTS:
        part = trimesh.creation.icosphere(subdivisions=3)
        part.apply_scale(radii)
        part.apply_transform(trimesh.transformations.rotation_matrix(np.radians(degrees), [0, 0, 1]))
        part.apply_translation(centre)
        parts.append(part)
    return trimesh.util.concatenate(parts)


if __name__ == "__main__":
    out = Path(__file__).with_name("blob_bunny.obj")
    blob_bunny().export(out)
    print(f"wrote {out}")
