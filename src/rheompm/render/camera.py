"""A pinhole camera that frames an axis-aligned domain from the front (+z), above and slightly to the
right, with y up."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_VIEW_DIRECTION = np.array([0.45, 0.6, 1.0])  # from the domain centre towards the eye
_FIELD_OF_VIEW_DEG = 30.0
_MARGIN = 0.06  # fraction of the picture left free around the domain box


@dataclass(frozen=True)
class Camera:
    eye: np.ndarray
    right: np.ndarray
    up: np.ndarray
    forward: np.ndarray
    focal: float  # pixels
    principal: tuple[float, float]  # pixel where the optical axis lands

    @classmethod
    def framing(cls, lo, hi, width: int, height: int) -> Camera:
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        center, diagonal = (lo + hi) / 2, float(np.linalg.norm(hi - lo))
        toward_eye = _VIEW_DIRECTION / np.linalg.norm(_VIEW_DIRECTION)
        distance = diagonal / 2 / np.tan(np.radians(_FIELD_OF_VIEW_DEG) / 2)
        forward = -toward_eye
        right = np.cross(forward, [0.0, 1.0, 0.0])
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        draft = cls(center + distance * toward_eye, right, up, forward, 1.0, (0.0, 0.0))
        # Scale and shift so the projected domain box fills the picture with a margin, centred.
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        u, v, _ = draft.project(corners)
        focal = min(width * (1 - 2 * _MARGIN) / np.ptp(u), height * (1 - 2 * _MARGIN) / np.ptp(v))
        principal = (width / 2 - focal * (u.min() + u.max()) / 2, height / 2 - focal * (v.min() + v.max()) / 2)
        return cls(draft.eye, right, up, forward, float(focal), principal)

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pixel column, pixel row (down) and depth along the view axis of world points (N, 3)."""
        rel = np.asarray(points, float) - self.eye
        depth = rel @ self.forward
        u = self.principal[0] + self.focal * (rel @ self.right) / depth
        v = self.principal[1] - self.focal * (rel @ self.up) / depth
        return u, v, depth

    def rays(self, width: int, height: int) -> np.ndarray:
        """World direction through each pixel centre, (height, width, 3), scaled so its depth is 1."""
        cols = (np.arange(width) + 0.5 - self.principal[0]) / self.focal
        rows = (np.arange(height) + 0.5 - self.principal[1]) / self.focal
        return (self.forward + cols[None, :, None] * self.right - rows[:, None, None] * self.up)
