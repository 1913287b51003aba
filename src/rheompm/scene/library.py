"""The scenes that ship with rheompm (the repository's scenes/, installed into the package as
rheompm/scenes): found by file name or by bare name, from a checkout or from an installed package."""
from __future__ import annotations

from importlib import resources
from pathlib import Path

from ..errors import InputError


def scenes_dir() -> Path:
    """scenes/ of the source checkout when running from one (edits show at once), else the copy
    installed with the package."""
    checkout = Path(__file__).resolve().parents[3] / "scenes"
    if checkout.is_dir():
        return checkout
    return Path(str(resources.files("rheompm") / "scenes"))


def shipped_scenes() -> list[str]:
    return sorted(p.stem for p in scenes_dir().glob("*.toml"))


def shipped_scene(name: str) -> Path:
    """The path of a shipped scene given as ``cube_impact_1`` or ``cube_impact_1.toml``."""
    path = scenes_dir() / (name if name.endswith(".toml") else f"{name}.toml")
    if not path.is_file():
        raise InputError(f"no shipped scene {name!r}; shipped scenes: {', '.join(shipped_scenes())}")
    return path


def resolve_scene(argument: str) -> Path:
    """A scene argument of `rheompm run`: an existing file, else the name of a shipped scene."""
    path = Path(argument)
    if path.is_file():
        return path
    if path.parent == Path(".") and (scenes_dir() / f"{path.stem}.toml").is_file():
        return scenes_dir() / f"{path.stem}.toml"
    raise InputError(f"scene file {argument} not found (shipped scenes, usable by name: "
                     f"{', '.join(shipped_scenes())})")
