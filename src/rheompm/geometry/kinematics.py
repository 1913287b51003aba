"""Scripted rigid motion: keyframed poses (centre, rotation) interpolated in time, and the pose and
velocity of a collider over one time step."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation


@dataclass(frozen=True)
class StepPose:
    """The pose at the end of a step, world = R @ local + center, and the rigid velocity that carries
    the start pose to it over the step: v at the centre and the angular velocity omega (world axes)."""

    R: np.ndarray
    center: np.ndarray
    velocity: np.ndarray
    omega: np.ndarray

    def core_args(self) -> tuple[list, list, list, list]:
        return self.R.reshape(-1).tolist(), self.center.tolist(), self.velocity.tolist(), self.omega.tolist()


class Motion:
    """Poses at keyframe times; held before the first and after the last. The centre and the three
    rotation angles (degrees about x, then y, then z, fixed axes) are interpolated channel by channel,
    as animation tools do, so [0, 720, 0] after [0, 0, 0] turns twice. ``linear``: at constant rate
    within each segment; ``smooth``: eased in and out (u -> 3u^2 - 2u^3), so the object starts and stops
    at every keyframe with zero velocity."""

    def __init__(self, times, centers, rotations_deg, interpolation: str = "linear"):
        self.times = np.asarray(times, dtype=float).reshape(-1)
        self.centers = np.asarray(centers, dtype=float).reshape(-1, 3)
        self.angles = np.asarray(rotations_deg, dtype=float).reshape(-1, 3)
        if len(self.times) != len(self.centers) or len(self.times) != len(self.angles) or np.any(np.diff(self.times) <= 0):
            raise ValueError("keyframe times must increase, one centre and rotation each")
        if interpolation not in ("linear", "smooth"):
            raise ValueError(f"interpolation {interpolation!r}: use 'linear' or 'smooth'")
        self.smooth = interpolation == "smooth"

    @classmethod
    def static(cls, center, rotation_deg) -> "Motion":
        return cls([0.0], [center], [rotation_deg])

    @property
    def moves(self) -> bool:
        return len(self.times) > 1

    def _warped_time(self, t: float) -> float:
        t = float(np.clip(t, self.times[0], self.times[-1]))
        if not self.smooth or not self.moves:
            return t
        k = min(int(np.searchsorted(self.times, t, side="right")) - 1, len(self.times) - 2)
        t0, t1 = self.times[k], self.times[k + 1]
        u = (t - t0) / (t1 - t0)
        return t0 + (3 * u * u - 2 * u ** 3) * (t1 - t0)

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(R, centre) at time t."""
        s = self._warped_time(t)
        centre = np.array([np.interp(s, self.times, self.centers[:, a]) for a in range(3)])
        angles = [np.interp(s, self.times, self.angles[:, a]) for a in range(3)]
        return Rotation.from_euler("xyz", angles, degrees=True).as_matrix(), centre

    def step_pose(self, t0: float, t1: float) -> StepPose:
        R1, c1 = self.pose(t1)
        if not self.moves or t1 <= t0:
            return StepPose(R1, c1, np.zeros(3), np.zeros(3))
        R0, c0 = self.pose(t0)
        dt = t1 - t0
        omega = Rotation.from_matrix(R1 @ R0.T).as_rotvec() / dt
        return StepPose(R1, c1, (c1 - c0) / dt, omega)
