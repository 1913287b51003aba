"""The memory a run needs, estimated from the scene before anything is allocated, and what the machine
has. Run.start refuses a run whose estimate exceeds the available memory unless the user overrides it
(`--allow-large-memory`, or RHEOMPM_ALLOW_LARGE_MEMORY=1); docs/outputs.md, "Memory".

Per particle: the arrays the scene carries, their backup under undo by copy, the step's scratch and what
frames and checkpoints add; per node: the occupied nodes (the grid is resident only where the particles
are) and, in thermal scenes, the heat grid's share of them. docs/performance.md, "Memory estimate", has the
measurements the figures come from and checks them against measured peak RSS."""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

#: Bytes per particle of the arrays every scene carries: x, v, a (72); mass, volume0, J (24); rho, rho' (16);
#: material (4); id (8); sigma_L and p in single precision (28). docs/outputs.md lists the arrays.
CARRIED_BYTES = 152
#: The arrays only some scenes carry: C (APIC), F (a material that can be solid), sigma_NL and its rate (a
#: non-local material), T and T' (heat transfer), q_NL and its rate (tau > 0 and F_T < 1).
OPTIONAL_BYTES = {"C": 72, "F": 72, "sigma_nl": 96, "T": 16, "q_nl": 48}
#: Of the carried arrays, those a step does not write (mass, volume0, material, id): not in the backup.
UNWRITTEN_BYTES = 28
#: The step's per-particle scratch: the predicted position (24), block index and sort order.
STEP_SCRATCH_BYTES = 32
#: The semi-implicit and partitioned steps' per-particle coefficients (ImplicitWork: 18 values).
IMPLICIT_SCRATCH_BYTES = 145
#: What a whole run adds per particle to the solver's peak: a frame's float32 copy and a checkpoint's
#: serialization buffer while they are written, seeding's temporaries (measured: run 658 B against the
#: solver's 487 B per particle at 2 M particles, docs/performance.md, "Memory estimate"; rounded up).
RUN_EXTRA_BYTES = 190
#: Per occupied node (the nodes of the blocks the particles reach): the two-cache-line node (128 B), its
#: flags and the pages around it that the lazily zeroed grid makes resident.
BYTES_PER_NODE = 150
#: Per occupied node in thermal scenes: the heat grid's 45 values per node (its fields, the solve's vectors,
#: the fine multigrid level, the coupling's buffers) and the coarse levels. Its vectors are block-major and
#: lazily zeroed, so they are resident per page of 8 blocks (a 4 x 4 x 32-node column) around the occupied
#: blocks: the rounding to pages is in the figure for bodies about 40 nodes across (measured below).
BYTES_PER_HEAT_NODE = 400
#: Occupied nodes per cell holding particles: the blocks of 4^3 nodes around the particles (measured 1.3 for
#: a large block, 3.5 for a 20-node cube; the larger figure).
OCCUPIED_NODES_PER_CELL = 3.5
#: Per grid node, occupied or not: block tables of the sparse flags, the sort's block offsets.
BYTES_PER_GRID_NODE = 1.0
#: The interpreter, numpy, the core and the plotting libraries.
BASE_BYTES = 260 * 2**20
#: Nodes outside the domain on each side (kPad in cpp/src/mpm_state.hpp).
GRID_PAD = 2
OVERRIDE_ENV = "RHEOMPM_ALLOW_LARGE_MEMORY"


def particle_bytes(carried: frozenset[str] = frozenset({"C"}), copy_undo: bool = True, implicit: bool = False,
                   run: bool = True) -> int:
    """Peak bytes per particle: the carried arrays (names of OPTIONAL_BYTES), their backup under undo by copy,
    the step's scratch, and (run) what frames and checkpoints add."""
    arrays = CARRIED_BYTES + sum(OPTIONAL_BYTES[name] for name in carried)
    backup = arrays - UNWRITTEN_BYTES if copy_undo else 0
    scratch = STEP_SCRATCH_BYTES + (IMPLICIT_SCRATCH_BYTES if implicit else 0)
    return arrays + backup + scratch + (RUN_EXTRA_BYTES if run else 0)


@dataclass(frozen=True)
class MemoryEstimate:
    particles: int
    nodes: int
    thermal: bool
    #: particle_bytes() of the scene (the default: APIC, undo by copy, no other optional array)
    bytes_per_particle: int = particle_bytes()
    #: the mean particles per cell of the scene's bodies and emitters
    particles_per_cell: float = 8.0

    @property
    def occupied_nodes(self) -> int:
        return int(min(self.nodes, OCCUPIED_NODES_PER_CELL * self.particles / self.particles_per_cell))

    @property
    def grid_bytes(self) -> int:
        """The nodes' share: every node's small dense part, the occupied nodes, their heat grid."""
        occupied = self.occupied_nodes
        heat = BYTES_PER_HEAT_NODE * occupied if self.thermal else 0
        return int(self.nodes * BYTES_PER_GRID_NODE + occupied * BYTES_PER_NODE + heat)

    @property
    def bytes(self) -> int:
        return int(BASE_BYTES + self.particles * self.bytes_per_particle + self.grid_bytes)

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


def carried_optional_arrays(scene) -> frozenset[str]:
    """The optional particle arrays (OPTIONAL_BYTES) a scene's solver allocates (Solver::carries_*)."""
    import warnings

    from ..scene.to_model import material_model

    with warnings.catch_warnings():  # the run builds the materials again and warns then
        warnings.simplefilter("ignore")
        nonlocal_ = any(material_model(i, m).nonlocal_ for i, m in enumerate(scene.materials))
    carried = {"C"} if scene.solver.transfer == "apic" else set()
    if nonlocal_:
        carried.add("sigma_nl")
    if scene.thermal_enabled:
        carried.add("T")
        if any(m.melting_point is not None for m in scene.materials):
            carried.add("F")
        if any(m.tau > 0 and m.F_T < 1 for m in scene.materials):
            carried.add("q_nl")
    return frozenset(carried)


def estimate_scene(scene) -> MemoryEstimate:
    """Particles (bodies plus everything the emitters insert by time.end), grid nodes and the bytes per
    particle of what the scene carries."""
    from ..scene.to_model import emitter_knots
    from ..simulation import Simulation

    dx = scene.domain.cell_size
    particles = cells = 0.0
    for body in scene.bodies:
        count = body_volume(body) * body.particles_per_cell / dx**3
        particles += count
        cells += count / body.particles_per_cell
    for e in scene.emitters:
        *_, volume_v = emitter_knots(e, scene.time.end)
        count = (float(volume_v[-1]) if len(volume_v) else 0.0) * e.particles_per_cell / dx**3
        particles += count
        cells += count / e.particles_per_cell
    dims = [math.ceil(s / dx - 1e-9) + 2 * GRID_PAD + 1 for s in scene.domain.size]
    undo = scene.solver.undo
    copy_undo = undo == "copy" or (undo == "auto" and particles < Simulation.AUTO_REPLAY_PARTICLES)
    per_particle = particle_bytes(carried_optional_arrays(scene), copy_undo,
                                  implicit=scene.solver.scheme.startswith(("semi-implicit", "partitioned")))
    return MemoryEstimate(int(particles), int(math.prod(dims)), bool(scene.thermal_enabled), per_particle,
                          particles / cells if cells > 0 else 8.0)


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
