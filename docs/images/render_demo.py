"""Regenerates docs/images/render-demo.png: the preview renderer on SYNTHETIC particles (a cube squashed
into a puddle and an upright cube, 2 x 40^3 particles), not a simulation result.

    python docs/images/render_demo.py docs/images/render-demo.png
"""
import sys

import numpy as np

from rheompm.render import render_particles


def lattice_cube(center, size, per_side):
    g = (np.arange(per_side) + 0.5) / per_side - 0.5
    return np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3) * size + center


puddle = lattice_cube(np.array([0.28, 0.2, 0.5]), 0.25, 40)
puddle = (puddle - [0.28, 0.075, 0.5]) * [1.6, 0.35, 1.6] + [0.28, 0.02, 0.5]
cube = lattice_cube(np.array([0.72, 0.45, 0.5]), 0.25, 40)
speed = np.r_[3 * np.linalg.norm(puddle - [0.28, 0, 0.5], axis=1), 2.0 + cube[:, 1] - 0.45]
render_particles(sys.argv[1], np.r_[puddle, cube], speed, [0, 0, 0], [1, 1, 1],
                 title="two cubes  t = 0.40 s", label="speed [m/s]")
