"""The memory a run needs, estimated from the scene before anything is allocated, and what the machine
has. Run.start refuses a run whose estimate exceeds the available memory unless the user overrides it
(`--allow-large-memory`, or RHEOMPM_ALLOW_LARGE_MEMORY=1); docs/outputs.md, "Memory".

The per-particle and per-node figures are peak RSS measured on whole runs (frames and checkpoints
written), not counted array sizes: docs/performance.md, "Memory estimate", has the measurements."""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

#: Peak RSS per particle of a run: the solver's arrays and scratch (about 530 B) plus the copies that
#: checkpoints, frame files and seeding make while they run (measured 910 B; 10 % margin).
BYTES_PER_PARTICLE = 1000
#: Per grid node: the two-cache-line node (128 B) and its boundary/collider flags.
BYTES_PER_NODE = 135
#: Extra per node in thermal scenes: the heat grid's fields, its multigrid levels and transfer buffers.
BYTES_PER_HEAT_NODE = 340
#: The interpreter, numpy, the core and the plotting libraries.
BASE_BYTES = 260 * 2**20
#: Nodes outside the domain on each side (kPad in cpp/src/mpm_state.hpp).
GRID_PAD = 2
OVERRIDE_ENV = "RHEOMPM_ALLOW_LARGE_MEMORY"


@dataclass(frozen=True)
class MemoryEstimate:
    particles: int
    nodes: int
    thermal: bool

    @property
    def bytes(self) -> int:
        per_node = BYTES_PER_NODE + (BYTES_PER_HEAT_NODE if self.thermal else 0)
        return int(BASE_BYTES + self.particles * BYTES_PER_PARTICLE + self.nodes * per_node)

    def describe(self) -> str:
        return (f"about {format_bytes(self.bytes)} ({self.particles:,} particles, {self.nodes:,} grid nodes"
                f"{', heat grid' if self.thermal else ''})")


def format_bytes(n: float) -> str:
    for unit in ("B", "KB", "MB", "GB", "TB", "PB"):
        if abs(n) < 1024 or unit == "PB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} PB"


def body_volume(body) -> float:
    """Volume of a scene body [m^3] (a mesh: the volume its triangles enclose)."""
    if body.shape == "box":
        return math.prod(body.size)
    if body.shape == "sphere":
        return 4.0 / 3.0 * math.pi * body.radius**3
    if body.shape == "cylinder":
        return math.pi * body.radius**2 * body.height
    import numpy as np

    from ..geometry.mesh import load_mesh

    mesh = load_mesh(body.path)
    v = mesh.vertices[mesh.faces]
    enclosed = abs(float(np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum()) / 6.0)
    return enclosed * math.prod(body.scale)


def estimate_scene(scene) -> MemoryEstimate:
    """Particles (bodies plus everything the emitters insert by time.end) and grid nodes of a scene."""
    from ..scene.to_model import emitter_knots

    dx = scene.domain.cell_size
    particles = 0.0
    for body in scene.bodies:
        particles += body_volume(body) * body.particles_per_cell / dx**3
    for e in scene.emitters:
        *_, volume_v = emitter_knots(e, scene.time.end)
        particles += (float(volume_v[-1]) if len(volume_v) else 0.0) * e.particles_per_cell / dx**3
    nodes = math.prod(math.ceil(s / dx - 1e-9) + 2 * GRID_PAD + 1 for s in scene.domain.size)
    return MemoryEstimate(int(particles), int(nodes), bool(scene.thermal_enabled))


def available_bytes() -> int | None:
    """Memory this process can still take: MemAvailable, capped by a cgroup limit and RLIMIT_AS."""
    found = []
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    found.append(int(line.split()[1]) * 1024)
    except (OSError, ValueError, IndexError):
        try:
            found.append(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
        except (OSError, ValueError):
            pass
    try:
        limit = open("/sys/fs/cgroup/memory.max").read().strip()
        if limit != "max":
            used = int(open("/sys/fs/cgroup/memory.current").read())
            found.append(int(limit) - used)
    except (OSError, ValueError):
        pass
    try:
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
        if soft != resource.RLIM_INFINITY:
            found.append(soft)
    except (ImportError, OSError, ValueError):
        pass
    return max(0, min(found)) if found else None


def override_requested(flag: bool = False) -> bool:
    return flag or os.environ.get(OVERRIDE_ENV, "").strip().lower() in ("1", "true", "yes")


def check_fits(estimate: MemoryEstimate, allow_large: bool = False) -> int | None:
    """Raise InputError when the estimate exceeds the available memory (unless overridden); returns
    the available bytes (None where unknown)."""
    from ..errors import InputError

    available = available_bytes()
    if available is not None and estimate.bytes > available and not override_requested(allow_large):
        raise InputError(
            f"this run needs {estimate.describe()}, more than the {format_bytes(available)} of memory available. "
            "Use a coarser grid (--grid N or domain.cells / domain.dx), fewer particles (smaller bodies, "
            "bodies.N.particles_per_cell = 1) or a larger machine; if the estimate is wrong for your scene, "
            f"--allow-large-memory (or {OVERRIDE_ENV}=1) runs it anyway")
    return available
