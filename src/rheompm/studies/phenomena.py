"""Measuring the phenomena the paper's scenes show, from particle positions and velocities over time:
the frequency of liquid rope coiling (against the scalings of Ribe 2004), the die swell of a jet below an
orifice, and the rebound of a dropped body. Pure NumPy on arrays; scripts/paper_scale.py feeds them from runs.
docs/validation.md, "The paper's phenomena", has the definitions and the numbers."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


# ---- rope coiling ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RopeSample:
    """The lowest segment of the falling rope in one frame."""

    t: float
    dx: float  # its centroid's offset from the nozzle axis along x [m]
    dz: float  # and along z [m]
    speed: float  # its mean downward speed [m/s]: U1, the speed at the contact
    height: float  # its mean height [m]
    count: int


def lowest_rope_segment(t: float, x: np.ndarray, v: np.ndarray, axis_xz, falling_speed: float,
                        fraction: float = 0.05, min_count: int = 8) -> RopeSample | None:
    """The lowest ``fraction`` (by height) of the particles still falling faster than ``falling_speed``:
    the rope just above where it lands on the pile or the plate (the pile's particles are slow). None when
    fewer than ``min_count`` particles fall."""
    falling = -v[:, 1] > falling_speed
    if falling.sum() < min_count:
        return None
    xf, vf = x[falling], v[falling]
    n = max(min_count, int(round(fraction * len(xf))))
    low = np.argsort(xf[:, 1])[:n]
    return RopeSample(t, float(xf[low, 0].mean() - axis_xz[0]), float(xf[low, 2].mean() - axis_xz[1]),
                      float(-vf[low, 1].mean()), float(xf[low, 1].mean()), int(n))


@dataclass(frozen=True)
class ContactOscillation:
    """The lowest rope segment's sideways motion about its own slowly drifting centre, as one complex signal
    s = dx + i dz: a coil is a single frequency of one sign (s ~ exp(i Omega t)), a fold swinging back and
    forth in a plane has equal powers at +omega and -omega."""

    frequency: float  # the dominant angular frequency |omega| [rad/s]
    polarization: float  # (P+ - P-) / (P+ + P-) at it: +1 a coil turning from +x towards +z, -1 the other sense, 0 a fold
    amplitude: float  # rms distance of the segment from its running centre [m]

    def kind(self, rope_radius: float) -> str:
        """The motion's kind: "coiling", "folding", or "none" (the segment sways less than half the rope's radius)."""
        if self.amplitude < 0.5 * rope_radius:
            return "none"
        return "coiling" if abs(self.polarization) >= 0.5 else "folding"


def contact_oscillation(samples: list[RopeSample], centre_window: float = 0.25) -> ContactOscillation:
    """Dominant frequency and sense of the segment's motion: the running mean over ``centre_window`` seconds
    (longer than a few periods) is taken out, so a pile that drifts sideways does not count, then the peak of
    the Hann-windowed spectrum of s = dx + i dz among periods shorter than the window. The samples must be
    equally spaced in time (one per frame)."""
    if len(samples) < 16:
        raise ValueError(f"need at least 16 frames with a falling rope to measure its oscillation, got {len(samples)}")
    t = np.array([s.t for s in samples])
    step = float(np.median(np.diff(t)))
    s = np.array([complex(r.dx, r.dz) for r in samples])
    half = max(1, int(round(0.5 * centre_window / step)))
    kernel = np.ones(2 * half + 1) / (2 * half + 1)
    padded = np.concatenate([np.full(half, s[0]), s, np.full(half, s[-1])])
    centre = np.convolve(padded, kernel, mode="valid")
    d = s - centre
    spectrum = np.abs(np.fft.fft(d * np.hanning(len(d)))) ** 2
    freq = 2 * np.pi * np.fft.fftfreq(len(d), step)
    usable = np.abs(freq) >= 2 * np.pi / centre_window
    if not usable.any():
        raise ValueError("the frames span too short a time to find a period shorter than the centre window")
    peak = abs(float(freq[usable][np.argmax(spectrum[usable])]))
    plus, minus = (float(spectrum[np.argmin(np.abs(freq - w))]) for w in (peak, -peak))
    polarization = float((plus - minus) / (plus + minus)) if plus + minus > 0 else 0.0
    return ContactOscillation(peak, polarization, float(np.sqrt(np.mean(np.abs(d) ** 2))))


@dataclass(frozen=True)
class CoilingMeasurement:
    frequency: float  # mean angular velocity of the lowest segment about the axis [rad/s], signed
    turns: float  # net turns about the axis over the window
    offset: float  # median distance of the segment from the axis [m]
    contact_speed: float  # median U1 [m/s]
    samples: int
    duration: float  # [s]

    def coils(self, rope_radius: float, min_turns: float = 2.0) -> bool:
        """Coiling: the contact point circles the axis (at least ``min_turns`` net turns) at a distance
        of at least the rope's radius. Piling or folding back and forth gives few net turns."""
        return abs(self.turns) >= min_turns and self.offset >= rope_radius


def coiling_frequency(samples: list[RopeSample]) -> CoilingMeasurement:
    """Net rotation of the lowest rope segment about the axis, from the area its centroid sweeps: turns =
    signed swept area / (pi <r^2>), exact for a circle and 0 for a rope folding back and forth through the
    axis (where an unwrapped azimuth would jump by +-pi). The frames must be close enough that the segment
    turns well under half a turn between two of them. Positive: the azimuth atan2(z, x) grows (from +x
    towards +z)."""
    if len(samples) < 3:
        raise ValueError(f"need at least 3 frames with a falling rope to measure coiling, got {len(samples)}")
    t = np.array([s.t for s in samples])
    dx, dz = np.array([s.dx for s in samples]), np.array([s.dz for s in samples])
    area = 0.5 * float(np.sum(dx[:-1] * dz[1:] - dz[:-1] * dx[1:]))
    r2 = float(np.mean(dx * dx + dz * dz))
    turns = area / (np.pi * r2) if r2 > 0 else 0.0
    duration = float(t[-1] - t[0])
    return CoilingMeasurement(2 * np.pi * turns / duration, turns, float(np.median(np.hypot(dx, dz))),
                              float(np.median([s.speed for s in samples])), len(samples), duration)


@dataclass(frozen=True)
class CoilingScales:
    """Ribe (2004)'s scalings of the steady coiling frequency (rad/s), prefactors O(1) omitted. With the
    rope's radius a1 and speed U1 where it lands (Q = pi a1^2 U1), fall height H, kinematic viscosity nu:
    viscous Omega_V = U1 / H; gravitational Omega_G = (g Q^3 / (nu a1^8))^(1/4);
    inertial Omega_I = (Q^4 / (nu a1^10))^(1/3). docs/validation.md has the derivation by balance."""

    viscous: float
    gravitational: float
    inertial: float
    rope_radius: float  # a1 [m]
    coil_radius: float  # gravitational coil radius (nu a1^2 U1 / g)^(1/4) [m]; Omega_G ~ U1 / it


def coiling_scales(flow_rate: float, contact_speed: float, fall_height: float, nu: float,
                   g: float = 9.81) -> CoilingScales:
    a1 = float(np.sqrt(flow_rate / (np.pi * contact_speed)))
    return CoilingScales(contact_speed / fall_height, (g * flow_rate ** 3 / (nu * a1 ** 8)) ** 0.25,
                         (flow_rate ** 4 / (nu * a1 ** 10)) ** (1 / 3), a1,
                         (nu * a1 * a1 * contact_speed / g) ** 0.25)


def rope_scales(samples: list[RopeSample], flow_rate: float, nozzle_height: float, nu: float) -> tuple[CoilingScales, float]:
    """Ribe's scales for the rope the samples saw, and its fall height: U1 the segments' median speed, H the
    nozzle's height above their median height."""
    fall = nozzle_height - float(np.median([s.height for s in samples]))
    return coiling_scales(flow_rate, float(np.median([s.speed for s in samples])), fall, nu), fall


# ---- die swell ------------------------------------------------------------------------------------------
def jet_radius(x: np.ndarray, y_lo: float, y_hi: float, min_count: int = 8) -> float:
    """Radius of the liquid crossing the slab y_lo <= y < y_hi, as a filled disk's: sqrt(2 <r^2>) about the
    jet's own centroid, so a stream that drifts sideways is not counted as swollen (a disk of radius R has
    <r^2> = R^2 / 2); nan with fewer than ``min_count`` particles in the slab."""
    slab = x[(x[:, 1] >= y_lo) & (x[:, 1] < y_hi)]
    if len(slab) < min_count:
        return float("nan")
    dx, dz = slab[:, 0] - slab[:, 0].mean(), slab[:, 2] - slab[:, 2].mean()
    return float(np.sqrt(2.0 * np.mean(dx * dx + dz * dz)))


def swell_ratio(frames: list[np.ndarray], orifice_y: float, slab: float, below: float) -> dict:
    """Die swell: the jet's radius in a slab ``below`` metres under the orifice over the liquid's radius in
    the orifice (the same estimator, slabs ``slab`` thick), the median over the frames where both are
    measured."""
    inside, under = [], []
    for x in frames:
        r0 = jet_radius(x, orifice_y - slab / 2, orifice_y + slab / 2)
        r1 = jet_radius(x, orifice_y - below - slab / 2, orifice_y - below + slab / 2)
        if np.isfinite(r0) and np.isfinite(r1):
            inside.append(r0)
            under.append(r1)
    if not inside:
        raise ValueError("no frame has liquid both in the orifice and below it: is the stream running?")
    ratios = np.array(under) / np.array(inside)
    return dict(ratio=float(np.median(ratios)), orifice_radius=float(np.median(inside)),
                jet_radius=float(np.median(under)), frames=len(ratios))


# ---- rebound --------------------------------------------------------------------------------------------
def rebound(t: np.ndarray, height: np.ndarray, tolerance: float = 0.02) -> dict:
    """The first rebound of a dropped body from its height trace (centroid or top) over time: the first
    low point that the body rises from by more than ``tolerance`` x its drop (the impact's deepest squash),
    and the highest point of that rise. ``rise`` = peak - low; ``fraction`` = rise / (first - low):
    0 for a body that settles (then low is its lowest point), about 1 for an elastic bounce."""
    t, height = np.asarray(t, float), np.asarray(height, float)
    if len(t) < 3:
        raise ValueError("need at least 3 heights to find a rebound")
    tol = tolerance * max(float(height[0] - height.min()), 1e-12)
    low, peak = int(np.argmin(height)), None
    running = 0
    for i in range(1, len(height)):
        if peak is None:
            if height[i] < height[running]:
                running = i
            elif height[i] > height[running] + tol:
                low, peak = running, i
        elif height[i] > height[peak]:
            peak = i
        elif height[i] < height[peak] - tol:
            break
    if peak is None:
        peak = low
    drop = float(height[0] - height[low])
    rise = float(height[peak] - height[low])
    return dict(t_first=float(t[0]), t_low=float(t[low]), low=float(height[low]), t_peak=float(t[peak]),
                peak=float(height[peak]), rise=rise, fraction=rise / drop if drop > 0 else 0.0)
