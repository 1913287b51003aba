"""A run as one USD stage (usd-core, the ``export`` extra) for Houdini (Solaris or a SOP USD Import),
Blender (File > Import > USD) and Omniverse.

Each frame is first written as its own small layer (``usd/frame_NNNNN.usdc``, samples at that frame's
time code only), so frames can be written as a run goes or in parallel; ``stitch_stage`` then merges
them with UsdUtils.StitchLayers into ``run.usdc``. Time code = frame number, timeCodesPerSecond = the
scene's fps; metres (metersPerUnit 1), up axis y. Prims, under the default prim /World:

- ``/World/particles`` UsdGeomPoints: points, velocities [m/s], widths (the particle spacing, so spheres
  touch), ids, and vertex primvars temperature, phase, material, pressure, J where the frame has them;
- ``/World/colliders/collider_K`` UsdGeomMesh per collider, time-sampled points;
- ``/World/surface`` UsdGeomMesh, the reconstructed liquid surface (when surfaces are on)."""
from __future__ import annotations

import os

import numpy as np

from ..errors import InputError
from .atomic import atomic_path
from .frame import ParticleFrame

PRIMVARS = ("temperature", "phase", "material", "pressure", "J")


def require_pxr():
    try:
        from pxr import Gf, Sdf, Usd, UsdGeom, UsdUtils, Vt  # noqa: F401
    except ImportError:
        raise InputError('USD output needs usd-core, which is in the export extra: pip install "rheompm[export]" '
                         '(or, in a source checkout, pip install ".[export]")') from None
    from pxr import Sdf, Usd, UsdGeom, UsdUtils, Vt
    return Sdf, Usd, UsdGeom, UsdUtils, Vt


def _new_stage(fps: float):
    _, Usd, UsdGeom, _, _ = require_pxr()
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetTimeCodesPerSecond(fps)
    stage.SetFramesPerSecond(fps)
    stage.SetDefaultPrim(UsdGeom.Xform.Define(stage, "/World").GetPrim())
    return stage


def _set_mesh(stage, path: str, vertices, triangles, time: float) -> None:
    _, _, UsdGeom, _, Vt = require_pxr()
    mesh = UsdGeom.Mesh.Define(stage, path)
    triangles = np.asarray(triangles, dtype=np.int32).reshape(-1, 3)
    mesh.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(np.asarray(vertices, dtype=np.float32).reshape(-1, 3)), time)
    mesh.GetFaceVertexCountsAttr().Set(Vt.IntArray.FromNumpy(np.full(len(triangles), 3, dtype=np.int32)), time)
    mesh.GetFaceVertexIndicesAttr().Set(Vt.IntArray.FromNumpy(triangles.reshape(-1)), time)
    mesh.GetSubdivisionSchemeAttr().Set(UsdGeom.Tokens.none)


def write_usd_frame(path: str | os.PathLike, frame: ParticleFrame, fps: float, width: float,
                    colliders=(), surface=None) -> None:
    """One frame's layer, atomically. ``colliders``: (vertices, triangles) per collider; ``surface``:
    a SurfaceMesh or None."""
    Sdf, _, UsdGeom, _, Vt = require_pxr()
    stage = _new_stage(fps)
    t = float(frame.frame)
    stage.SetStartTimeCode(t)
    stage.SetEndTimeCode(t)
    points = UsdGeom.Points.Define(stage, "/World/particles")
    count = len(frame)
    points.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(np.asarray(frame.positions, dtype=np.float32)), t)
    points.GetWidthsAttr().Set(Vt.FloatArray.FromNumpy(np.full(count, width, dtype=np.float32)), t)
    arrays = frame.arrays
    if "velocity" in arrays:
        points.GetVelocitiesAttr().Set(Vt.Vec3fArray.FromNumpy(np.asarray(arrays["velocity"], dtype=np.float32)), t)
    if "id" in arrays:
        points.GetIdsAttr().Set(Vt.Int64Array.FromNumpy(np.asarray(arrays["id"], dtype=np.int64)), t)
    primvars = UsdGeom.PrimvarsAPI(points)
    for name in PRIMVARS:
        if name not in arrays:
            continue
        values = np.asarray(arrays[name])
        if values.dtype.kind in "biu":
            kind, array = Sdf.ValueTypeNames.IntArray, Vt.IntArray.FromNumpy(values.astype(np.int32))
        else:
            kind, array = Sdf.ValueTypeNames.FloatArray, Vt.FloatArray.FromNumpy(values.astype(np.float32))
        primvars.CreatePrimvar(name, kind, UsdGeom.Tokens.vertex).Set(array, t)
    for k, (vertices, triangles) in enumerate(colliders):
        _set_mesh(stage, f"/World/colliders/collider_{k}", vertices, triangles, t)
    if surface is not None:
        _set_mesh(stage, "/World/surface", surface.vertices, surface.triangles, t)
    with atomic_path(path, suffix=".usdc") as tmp:
        stage.GetRootLayer().Export(str(tmp))


def stitch_stage(path: str | os.PathLike, frame_layers, fps: float) -> None:
    """Merge per-frame layers (in any order) into one stage at ``path`` (.usdc or .usda), atomically."""
    Sdf, _, _, UsdUtils, _ = require_pxr()
    frame_layers = [str(p) for p in frame_layers]
    if not frame_layers:
        raise InputError(f"cannot write {path}: no USD frame layers to stitch")
    stitched = Sdf.Layer.CreateAnonymous(".usdc")
    times = []
    for layer_path in frame_layers:
        layer = Sdf.Layer.FindOrOpen(layer_path)
        if layer is None:
            raise InputError(f"cannot read the USD frame layer {layer_path}")
        UsdUtils.StitchLayers(stitched, layer)
        times.append(layer.startTimeCode)
    stitched.startTimeCode, stitched.endTimeCode = min(times), max(times)
    stitched.timeCodesPerSecond = stitched.framesPerSecond = fps
    suffix = "." + str(path).rsplit(".", 1)[-1]
    with atomic_path(path, suffix=suffix) as tmp:
        stitched.Export(str(tmp))
