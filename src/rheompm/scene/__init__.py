"""Scene files: the TOML schema (schema.py) and loading with clear errors (loader.py)."""
from .loader import apply_overrides, grid_override, load_scene, scene_from_dict
from .schema import PARTICLE_ATTRIBUTES, PREVIEW_COLORS, Material, Scene

__all__ = [
    "PARTICLE_ATTRIBUTES", "PREVIEW_COLORS", "Material", "Scene",
    "apply_overrides", "grid_override", "load_scene", "scene_from_dict",
]
