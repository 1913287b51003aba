"""The scene-file schema (pydantic v2). Field-level rules live here; rules that relate several sections
(bodies inside the domain, material names) live in rheompm/scene/checks.py. docs/scene-format.md documents
every field; keep the two in step."""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Annotated, Literal, Union

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationInfo, field_validator, model_validator

from ..errors import InputError

# strict: a TOML string "1.0" is not silently accepted as a number; ints are still accepted as floats.
# allow_inf_nan=False: TOML has inf/nan literals, and no scene quantity may be non-finite.
_STRICT = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, validate_default=True)

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
PositiveVec3 = Annotated[list[Annotated[float, Field(gt=0)]], Field(min_length=3, max_length=3)]

#: Particle attributes a frame file can hold. Writers and the integrator may add names here; scene
#: validation accepts exactly this list.
PARTICLE_ATTRIBUTES = ("x", "v", "pressure", "stress_norm", "J", "material", "temperature", "phase",
                       "sigma_l", "sigma_nl", "stress")
#: Attributes that exist only in thermal scenes.
THERMAL_ATTRIBUTES = ("temperature", "phase")
#: Quantities the preview can colour by: "speed" = |v|, "height" = y, or a scalar attribute.
PREVIEW_COLORS = ("speed", "height", "pressure", "stress_norm", "J", "material", "temperature", "phase")
#: Files a run writes per frame besides its checkpoints (docs/outputs.md); "obj" = surfaces as OBJ.
OUTPUT_FORMATS = ("ply", "vtk", "usd", "obj")
VISCOSITY_FIELDS = ("model", "mu", "fv", "lambda_b", "lambda_0s", "alpha", "q", "g0")
WALL_NAMES = ("x_min", "x_max", "y_min", "y_max", "z_min", "z_max")


class Section(BaseModel):
    model_config = _STRICT


class Domain(Section):
    size: PositiveVec3
    origin: Vec3 = [0.0, 0.0, 0.0]
    cells: Annotated[int, Field(ge=1)] | None = None
    dx: Annotated[float, Field(gt=0)] | None = None

    @model_validator(mode="after")
    def _one_resolution(self) -> Domain:
        if (self.cells is None) == (self.dx is None):
            raise ValueError("give exactly one of `cells` (cells along the longest axis) or `dx` [m]")
        return self

    @property
    def lo(self) -> tuple[float, float, float]:
        return tuple(self.origin)

    @property
    def hi(self) -> tuple[float, float, float]:
        return tuple(o + s for o, s in zip(self.origin, self.size))

    @property
    def cell_size(self) -> float:
        """Grid spacing [m], whichever of cells/dx was given."""
        return self.dx if self.dx is not None else max(self.size) / self.cells

    @property
    def grid_cells(self) -> tuple[int, int, int]:
        """Cells per axis; the domain is covered, so the last cell may reach past domain.hi."""
        # The tolerance keeps 1.0/0.1 from becoming 11 cells through round-off.
        return tuple(max(1, math.ceil(s / self.cell_size - 1e-9)) for s in self.size)


class Time(Section):
    end: Annotated[float, Field(gt=0)]
    fps: Annotated[float, Field(gt=0)] = 30.0


class Solver(Section):
    scheme: Literal["explicit-gs4", "symplectic-euler", "semi-implicit-be", "semi-implicit-gs4",
                    "partitioned-gs4"] = "explicit-gs4"
    rho_inf: Annotated[float, Field(ge=0, le=1)] = 0.5
    rho_inf_s: Annotated[float, Field(ge=0, le=1)] = 0.5
    gs4_design: Literal["designed", "paper"] = "designed"
    flip: Annotated[float, Field(ge=0, le=1)] = 0.95
    # Velocity transfer: APIC (affine particle-in-cell, no transfer viscosity), or the paper's PIC/FLIP blend set
    # by flip (docs/derivations.md, "APIC").
    transfer: Literal["apic", "pic-flip"] = "apic"
    # The forces' pressure smoothed on the grid (P2G of m p, G2P): less particle-scale pressure noise.
    smooth_pressure: bool = False
    # Nodes beyond sticky/slip domain walls mirror the velocity inside, and the wall and collider nodes' v^n, a^n
    # obey the contacts before the stress phase (no first-cell pinning; opt-in until it is tested more widely).
    wall_ghosts: bool = False
    cfl: Annotated[float, Field(gt=0, le=1)] = 0.5
    max_dt: Annotated[float, Field(gt=0)] | None = None
    density: Literal["J", "continuity"] = "continuity"
    # A fixed step overriding the adaptive rule (frames are still landed on exactly).
    dt: Annotated[float, Field(gt=0)] | None = None
    # The semi-implicit schemes' linear solve: relative residual, iteration cap, preconditioner.
    linear_tolerance: Annotated[float, Field(gt=0, lt=1)] = 1e-4
    linear_max_iterations: Annotated[int, Field(ge=1)] = 500
    linear_preconditioner: Literal["multigrid", "block-jacobi", "jacobi"] = "multigrid"
    # The explicit schemes' pressure of free-surface particles: the EOS (Tait), or the zero normal traction
    # n . (-p I + sigma_v) . n = 0 of sec. 5.4 (eq. 29 as derived in docs/derivations.md).
    free_surface_pressure: Literal["tait", "normal-stress"] = "tait"
    # The partitioned scheme's pressure: one per grid cell, or trilinear on every second node (docs/derivations.md).
    pressure_space: Literal["cell", "coarse-linear"] = "cell"
    # The partitioned scheme's pressure solve: Jacobi, or Jacobi smoothing around a multigrid coarse correction.
    pressure_preconditioner: Literal["jacobi", "multigrid"] = "jacobi"
    # How a failed step is undone (docs/mpm.md, "Steps are transactional"): a backup copy of the arrays a step
    # writes (about 200 B per particle), or a snapshot spilled to a file in the run's directory every 16 steps
    # and the steps since re-run; auto: replay from 1 M particles on.
    undo: Literal["copy", "replay", "auto"] = "auto"

    @model_validator(mode="after")
    def _flip_is_the_blends(self) -> Solver:
        if "flip" in self.model_fields_set and self.transfer == "apic" and self.flip != Solver.model_fields["flip"].default:
            raise ValueError(f"flip = {self.flip} sets the PIC/FLIP blend, which transfer = \"apic\" (the default) does "
                             "not use: add transfer = \"pic-flip\" to keep the blend, or remove flip")
        return self

    @model_validator(mode="after")
    def _smoothing_needs_continuity(self) -> Solver:
        if self.smooth_pressure and self.density != "continuity":
            raise ValueError('smooth_pressure = true needs density = "continuity" (the default)')
        return self

    @model_validator(mode="after")
    def _pressure_space_is_partitioned(self) -> Solver:
        if self.pressure_space != "cell" and self.scheme != "partitioned-gs4":
            raise ValueError(f'pressure_space = "{self.pressure_space}" is the partitioned scheme\'s; scheme '
                             f'"{self.scheme}" has no pressure solve: remove the key or use scheme = "partitioned-gs4"')
        return self

    @model_validator(mode="after")
    def _pressure_preconditioner_is_partitioned(self) -> Solver:
        if self.pressure_preconditioner != "jacobi" and self.scheme != "partitioned-gs4":
            raise ValueError(f'pressure_preconditioner = "{self.pressure_preconditioner}" is the partitioned scheme\'s; '
                             f'scheme "{self.scheme}" has no pressure solve: remove the key or use scheme = "partitioned-gs4"')
        return self

    @model_validator(mode="after")
    def _surface_pressure_is_explicit(self) -> Solver:
        if self.free_surface_pressure != "tait" and self.scheme not in ("explicit-gs4", "symplectic-euler"):
            raise ValueError(
                f'free_surface_pressure = "{self.free_surface_pressure}" applies to the explicit schemes; '
                f'scheme "{self.scheme}" takes its pressure from its own solve (partitioned-gs4 already holds '
                'the free surface at the normal-stress pressure): remove the key or use scheme = "explicit-gs4"')
        return self

    @model_validator(mode="after")
    def _spurious_root_not_above_principal(self) -> Solver:
        if self.rho_inf_s > self.rho_inf:
            raise ValueError(
                f"rho_inf_s = {self.rho_inf_s} exceeds rho_inf = {self.rho_inf}; "
                "GS4 needs 0 <= rho_inf_s <= rho_inf <= 1"
            )
        return self


class Material(Section):
    name: Annotated[str, Field(min_length=1)]
    preset: str | None = None
    model: Literal["newtonian", "oldroyd-b", "ucm", "xpp"] | None = None
    mu: float | None = None
    fv: float | None = None
    lambda_b: float | None = None
    lambda_0s: float | None = None
    alpha: float | None = None
    q: float | None = None
    g0: float | None = None
    density: Annotated[float, Field(gt=0)] = 1000.0
    sound_speed: Annotated[float, Field(gt=0)]
    tait_gamma: Annotated[float, Field(ge=1)] = 7.0
    # Heat transfer and phase change (thermal scenes; docs/scene-format.md, "Thermal").
    conductivity: Annotated[float, Field(ge=0)] | None = None
    heat_capacity: Annotated[float, Field(gt=0)] | None = None
    F_T: Annotated[float, Field(ge=0, le=1)] = 1.0
    tau: Annotated[float, Field(ge=0)] = 0.0
    melting_point: float | None = None
    solid_shear_modulus: Annotated[float, Field(gt=0)] | None = None
    latent_heat: Annotated[float, Field(ge=0)] = 0.0  # L [J/kg], released over melting_range about T_m
    melting_range: Annotated[float, Field(gt=0)] | None = None  # required when latent_heat > 0
    viscosity_law: Literal["constant", "table", "cross-wlf"] = "constant"
    viscosity_table: Annotated[list[Annotated[list[float], Field(min_length=2, max_length=2)]],
                               Field(min_length=2, max_length=16)] | None = None
    cross_wlf: CrossWLF | None = None

    @model_validator(mode="after")
    def _has_viscosity(self) -> Material:
        if self.preset is None and self.model is None:
            raise ValueError("give a `preset` (a paper Table 4 name such as \"cube-impact-1\") or a `model`")
        return self

    def viscosity_fields(self) -> dict:
        """Keyword arguments for rheompm.physics.materials.viscosity(): the preset plus explicit overrides."""
        fields = {name: getattr(self, name) for name in VISCOSITY_FIELDS if getattr(self, name) is not None}
        return {"preset": self.preset, **fields}


class CrossWLF(Section):
    """eta0(T) = D1 exp(-A1 (T - T*)/(A2 + T - T*)), eta = eta0 / (1 + (eta0 rate / tau*)^(1 - n)).
    Defaults: the paper's sec. 6.1 values; tau_star is our reading (docs/derivations.md)."""

    D1: Annotated[float, Field(gt=0)] = 3.32e9
    A1: Annotated[float, Field(ge=0)] = 20.194
    A2: Annotated[float, Field(gt=0)] = 51.6
    T_star: float = 100.0
    tau_star: Annotated[float, Field(gt=0)] = 5.66e3
    one_minus_n: Annotated[float, Field(ge=0, le=1)] = 0.75


class _Body(Section):
    shape: str  # each shape narrows this to its Literal tag; declared here so it leads in resolved_toml()
    material: str
    particles_per_cell: Literal[1, 8, 27] = 8
    velocity: Vec3 = [0.0, 0.0, 0.0]
    center: Vec3
    temperature: float | None = None  # initial temperature (thermal scenes)


class Box(_Body):
    shape: Literal["box"]
    size: PositiveVec3

    def bounds(self) -> tuple[list[float], list[float]]:
        return ([c - s / 2 for c, s in zip(self.center, self.size)],
                [c + s / 2 for c, s in zip(self.center, self.size)])


class Sphere(_Body):
    shape: Literal["sphere"]
    radius: Annotated[float, Field(gt=0)]

    def bounds(self) -> tuple[list[float], list[float]]:
        return [c - self.radius for c in self.center], [c + self.radius for c in self.center]


class Cylinder(_Body):
    shape: Literal["cylinder"]
    radius: Annotated[float, Field(gt=0)]
    height: Annotated[float, Field(gt=0)]
    axis: Literal["x", "y", "z"] = "y"

    def bounds(self) -> tuple[list[float], list[float]]:
        half = [self.radius] * 3
        half["xyz".index(self.axis)] = self.height / 2
        return [c - h for c, h in zip(self.center, half)], [c + h for c, h in zip(self.center, half)]


def _uniform_scale(value):
    # A single number scales all axes alike; bool is an int in Python but no scale.
    return [value] * 3 if isinstance(value, (int, float)) and not isinstance(value, bool) else value


def _readable_solid_mesh(path: str, info: ValidationInfo) -> str:
    """Resolve a relative mesh path against the scene file's directory (the ``base_dir`` context of
    load_scene) and read the mesh now, so that a bad file is reported with the other problems."""
    from ..geometry.mesh import load_mesh

    resolved = Path((info.context or {}).get("base_dir", "."), os.path.expanduser(path)).absolute()
    try:
        load_mesh(resolved)
    except InputError as err:  # its message starts with the resolved path
        raise ValueError(str(err)) from None
    return str(resolved)


class MeshBody(_Body):
    """A triangle mesh file (OBJ, STL, PLY) filled by the winding number (rheompm/geometry/mesh.py)."""

    shape: Literal["mesh"]
    path: Annotated[str, Field(min_length=1)]
    scale: Annotated[PositiveVec3, BeforeValidator(_uniform_scale)] = [1.0, 1.0, 1.0]
    rotation: Vec3 = [0.0, 0.0, 0.0]  # degrees about x, then y, then z (fixed axes)

    _resolve_path = field_validator("path")(_readable_solid_mesh)

    def bounds(self) -> tuple[list[float], list[float]]:
        from ..geometry.mesh import load_mesh, placed_vertices

        v = placed_vertices(load_mesh(self.path), self.scale, self.rotation, self.center)
        return v.min(axis=0).tolist(), v.max(axis=0).tolist()


Body = Annotated[Union[Box, Sphere, Cylinder, MeshBody], Field(discriminator="shape")]


class Keyframe(Section):
    """A pose of a collider at time t; an omitted center or rotation is the collider's own."""

    t: Annotated[float, Field(ge=0)]
    center: Vec3 | None = None
    rotation: Vec3 | None = None  # degrees about x, then y, then z (fixed axes)


class _Collider(Section):
    """A rigid object the liquid cannot enter: a signed distance field evaluated at the grid nodes
    (rheompm/geometry/colliders.py, docs/colliders.md). Static unless keyframes script its pose."""

    shape: str  # narrowed by each shape, like bodies
    center: Vec3
    rotation: Vec3 = [0.0, 0.0, 0.0]
    type: Literal["sticky", "slip", "separate"] = "sticky"
    friction: Annotated[float, Field(ge=0)] = 0.0
    thickness: Annotated[float, Field(ge=0)] = 0.0  # > 0: only a shell this thick around the surface is solid
    invert: bool = False  # the solid is the outside (a container)
    temperature: float | None = None  # fixed temperature of its nodes (thermal scenes)
    keyframes: list[Keyframe] = []
    interpolation: Literal["linear", "smooth"] = "linear"

    @model_validator(mode="after")
    def _keyframes_in_order(self) -> _Collider:
        times = [k.t for k in self.keyframes]
        if any(b <= a for a, b in zip(times, times[1:])):
            raise ValueError(f"keyframes: times must increase, got {times}")
        return self


class BoxCollider(_Collider):
    shape: Literal["box"]
    size: PositiveVec3


class SphereCollider(_Collider):
    shape: Literal["sphere"]
    radius: Annotated[float, Field(gt=0)]


class CylinderCollider(_Collider):
    shape: Literal["cylinder"]
    radius: Annotated[float, Field(gt=0)]
    height: Annotated[float, Field(gt=0)]
    axis: Literal["x", "y", "z"] = "y"


class RevolveCollider(_Collider):
    """A surface of revolution about the local y axis from its meridian polyline [[r, y], ...]:
    closed, a solid; open, a sheet that needs a thickness (a bowl, a funnel, an hourglass)."""

    shape: Literal["revolve"]
    profile: Annotated[list[Annotated[list[float], Field(min_length=2, max_length=2)]], Field(min_length=2)]
    closed: bool = False

    @model_validator(mode="after")
    def _usable_profile(self) -> RevolveCollider:
        if any(r < 0 for r, _ in self.profile):
            raise ValueError("profile: radii (the first number of each point) must be >= 0")
        if not self.closed and self.thickness <= 0:
            raise ValueError("an open profile is a sheet: give it a thickness > 0 (or closed = true)")
        if self.closed and len(self.profile) < 3:
            raise ValueError("a closed profile needs at least 3 points")
        return self


class MeshCollider(_Collider):
    shape: Literal["mesh"]
    path: Annotated[str, Field(min_length=1)]
    scale: Annotated[PositiveVec3, BeforeValidator(_uniform_scale)] = [1.0, 1.0, 1.0]

    _resolve_path = field_validator("path")(_readable_solid_mesh)


Collider = Annotated[Union[BoxCollider, SphereCollider, CylinderCollider, RevolveCollider, MeshCollider],
                     Field(discriminator="shape")]


class PathPoint(Section):
    """A nozzle position at time t (emitter paths)."""

    t: Annotated[float, Field(ge=0)]  # s
    position: Vec3  # m


class GCodeProgram(Section):
    """A G-code file driving an emitter: scene position = offset + scale * R (printer position), with R
    turning the printer's Z-up frame into the scene's y-up one (docs/printing.md)."""

    file: Annotated[str, Field(min_length=1)]
    scale: Annotated[float, Field(gt=0)] = 1.0  # scene metres per printer metre; volumes scale by scale^3
    offset: Vec3 = [0.0, 0.0, 0.0]  # m, where the printer origin goes
    filament_diameter: Annotated[float, Field(gt=0)] = 1.75e-3  # m
    time_scale: Annotated[float, Field(gt=0)] = 1.0  # simulated seconds per printer second

    @field_validator("file")
    @classmethod
    def _readable_gcode(cls, path: str, info: ValidationInfo) -> str:
        """Resolve against the scene's directory like mesh paths, and parse now so that a bad file is
        reported with the other problems."""
        from ..sources.gcode import read_gcode

        resolved = Path((info.context or {}).get("base_dir", "."), os.path.expanduser(path)).absolute()
        try:
            read_gcode(resolved)
        except InputError as err:  # its message starts with the resolved path (and line)
            raise ValueError(str(err)) from None
        return str(resolved)


class Emitter(Section):
    """A nozzle: the volume source Q delta(x - x_s) of the paper's eq. 13, inserting particles."""

    material: str
    shape: Literal["point", "disk"] = "point"
    radius: Annotated[float, Field(gt=0)] | None = None  # m, disk only
    direction: Vec3 = [0.0, -1.0, 0.0]  # the nozzle's axis (and the disk's normal)
    velocity: Annotated[float, Field(gt=0)] | None = None  # m/s exit speed; default rate / area
    rate: Annotated[float, Field(gt=0)] | None = None  # m^3/s, with `path`
    path: Annotated[list[PathPoint], Field(min_length=1)] | None = None
    gcode: GCodeProgram | None = None
    start: Annotated[float, Field(ge=0)] = 0.0  # s
    end: Annotated[float, Field(gt=0)] | None = None  # s; default: the scene's time.end
    particles_per_cell: Literal[1, 8, 27] = 8
    temperature: float | None = None  # T_inj (thermal scenes)

    @model_validator(mode="after")
    def _consistent(self) -> Emitter:
        if self.gcode is not None and (self.rate is not None or self.path is not None):
            raise ValueError("give either `gcode` or `rate` with `path`, not both")
        if self.gcode is None and (self.rate is None or self.path is None):
            raise ValueError("give `rate` [m^3/s] and a keyframed `path` ([{t, position}, ...]), or `gcode`")
        if self.path is not None and any(b.t <= a.t for a, b in zip(self.path, self.path[1:])):
            raise ValueError(f"path: keyframe times must increase, got {[k.t for k in self.path]}")
        if (self.shape == "disk") != (self.radius is not None):
            raise ValueError("a \"disk\" emitter needs a `radius`; a \"point\" emitter has none")
        if not any(self.direction):
            raise ValueError("direction: must not be the zero vector")
        if self.end is not None and self.end <= self.start:
            raise ValueError(f"end = {self.end:g} s must come after start = {self.start:g} s")
        return self


class Wall(Section):
    type: Literal["sticky", "slip", "separate"] = "separate"
    friction: Annotated[float, Field(ge=0)] = 0.0
    temperature: float | None = None  # fixed temperature of the wall's nodes (thermal scenes)
    h: Annotated[float, Field(gt=0)] | None = None  # convective wall: -k dT/dn = h (T - T_ambient)
    T_ambient: float | None = None  # default: [thermal] ambient_temperature


class Ground(Wall):
    height: float


class Boundaries(Section):
    x_min: Wall = Wall()
    x_max: Wall = Wall()
    y_min: Wall = Wall()
    y_max: Wall = Wall()
    z_min: Wall = Wall()
    z_max: Wall = Wall()
    ground: Ground | None = None


class Thermal(Section):
    """Heat transfer on (its presence, or any material with a conductivity, enables it)."""

    surface_h: Annotated[float, Field(ge=0)] = 0.0  # free-surface convection coefficient (0: insulated)
    ambient_temperature: float = 0.0
    flip: Annotated[float, Field(ge=0, le=1)] = 1.0  # FLIP fraction of the temperature transfer
    # Heat solves repeated with the particles' transfer defect as a source (0: one solve, the particle
    # temperature is then first order in dt; 2: second order; docs/derivations.md, "Temperature on the
    # particles").
    transfer_corrections: Annotated[int, Field(ge=0, le=8)] = 1
    tol: Annotated[float, Field(gt=0, lt=1)] = 1e-10
    max_iter: Annotated[int, Field(ge=1)] = 200
    viscous_heating: bool = False  # (sigma_L + sigma_NL) : D of the liquid as a heat source


class Output(Section):
    attributes: list[Literal[PARTICLE_ATTRIBUTES]] = ["x", "v", "pressure", "J", "material"]
    frame_stride: Annotated[int, Field(ge=1)] = 1
    checkpoint_every: Annotated[int, Field(ge=0)] = 10
    preview: bool = True
    preview_color: Literal[PREVIEW_COLORS] = "speed"
    preview_resolution: Annotated[list[Annotated[int, Field(ge=16, le=8192)]], Field(min_length=2, max_length=2)] = [800, 600]
    formats: list[Literal[OUTPUT_FORMATS]] = ["ply"]
    surface: bool = False
    surface_smoothing: Annotated[int, Field(ge=0, le=200)] = 0

    @field_validator("formats", mode="before")
    @classmethod
    def _no_bgeo(cls, formats):
        from ..io.export import BGEO_REFUSAL

        if isinstance(formats, list) and "bgeo" in formats:
            raise ValueError(BGEO_REFUSAL)
        return formats

    @model_validator(mode="after")
    def _no_repeated_attributes(self) -> Output:
        repeated = sorted({a for a in self.attributes if self.attributes.count(a) > 1})
        if repeated:
            raise ValueError(f"attributes listed more than once: {', '.join(repeated)}")
        repeated = sorted({f for f in self.formats if self.formats.count(f) > 1})
        if repeated:
            raise ValueError(f"formats listed more than once: {', '.join(repeated)}")
        if "obj" in self.formats and not self.surface:
            raise ValueError('format "obj" writes the reconstructed surfaces: set surface = true as well')
        return self


class Scene(Section):
    domain: Domain
    gravity: Vec3 = [0.0, -9.81, 0.0]
    time: Time
    solver: Solver = Solver()
    materials: Annotated[list[Material], Field(min_length=1)]
    bodies: list[Body] = []
    emitters: list[Emitter] = []
    boundaries: Boundaries = Boundaries()
    colliders: list[Collider] = []
    thermal: Thermal | None = None
    output: Output = Output()

    @model_validator(mode="after")
    def _has_matter(self) -> Scene:
        if not self.bodies and not self.emitters:
            raise ValueError("bodies: give at least one body ([[bodies]]) or an emitter ([[emitters]])")
        return self

    @property
    def thermal_enabled(self) -> bool:
        return self.thermal is not None or any(m.conductivity is not None for m in self.materials)

    def material(self, name: str) -> Material:
        return next(m for m in self.materials if m.name == name)

    def resolved_toml(self) -> str:
        """The scene with every default filled in; load_scene() reads it back to an equal Scene."""
        import tomli_w

        # TOML has no null: unset optionals (dx or cells, max_dt, ground, viscosity fields) are left out.
        data = self.model_dump(exclude_none=True)
        for key in ("bodies", "emitters", "colliders"):  # an empty list is the default; TOML would print it as `x = []`
            if not data[key]:
                del data[key]
        return tomli_w.dumps(data)
