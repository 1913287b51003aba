"""Reading scene files: TOML -> overrides -> schema -> cross-section checks, every problem as InputError."""
from __future__ import annotations

import copy
import os

from pydantic import ValidationError

from ..errors import InputError
from ..io.tomlread import tomllib
from .checks import cross_section_problems
from .messages import format_validation_error
from .schema import Scene


# Resolution keys that replace each other: overriding one removes the other from the file's values.
_EXCLUSIVE = {("domain", "cells"): ("domain", "dx"), ("domain", "dx"): ("domain", "cells")}


def grid_override(cells: int) -> dict:
    """The overrides for ``--grid N``: N cells along the longest axis, replacing any dx."""
    return {"domain.cells": cells}


def apply_overrides(data: dict, overrides: dict) -> dict:
    """A copy of ``data`` with ``overrides`` applied. Keys are dotted paths ("solver.cfl", and with list
    indices "bodies.0.path") or nested dicts."""
    result = copy.deepcopy(data)
    for path, value in _flatten(overrides):
        table = result
        for key in path[:-1]:
            table = _child(table, key, path)
        if isinstance(table, list):
            table[_index(table, path[-1], path)] = value
        else:
            table[path[-1]] = value
        if path in _EXCLUSIVE:
            table.pop(_EXCLUSIVE[path][-1], None)
    return result


def _index(items: list, key: str, path: tuple) -> int:
    if not (key.isdigit() and int(key) < len(items)):
        raise InputError(f"override {'.'.join(path)}: {key!r} is not an index of a list of {len(items)}")
    return int(key)


def _child(table, key: str, path: tuple):
    if isinstance(table, list):
        return table[_index(table, key, path)]
    if not isinstance(table.get(key, {}), (dict, list)):
        raise InputError(f"override {'.'.join(path)}: {key} is not a table in the scene")
    return table.setdefault(key, {})


def _flatten(tree: dict, prefix: tuple = ()):
    for key, value in tree.items():
        path = prefix + tuple(str(key).split("."))
        if isinstance(value, dict):
            yield from _flatten(value, path)
        else:
            yield path, value


def scene_from_dict(data: dict, source: str = "scene", base_dir: str | os.PathLike = ".") -> Scene:
    """Validate a scene given as plain data (as parsed from TOML). ``source`` names it in messages;
    relative mesh paths are resolved against ``base_dir``."""
    try:
        scene = Scene.model_validate(data, context={"base_dir": base_dir})
    except ValidationError as err:
        problems = format_validation_error(err)
    else:
        problems = cross_section_problems(scene)
    if problems:
        noun = "problem" if len(problems) == 1 else "problems"
        listing = "\n".join(f"  - {p}" for p in problems)
        raise InputError(f"{source}: {len(problems)} {noun}:\n{listing}")
    return scene


def load_scene(path: str | os.PathLike, overrides: dict | None = None) -> Scene:
    """Read and validate a TOML scene file, applying command-line ``overrides`` first."""
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise InputError(f"scene file not found: {path}") from None
    except OSError as err:
        raise InputError(f"cannot read scene file {path}: {err.strerror}") from None
    except tomllib.TOMLDecodeError as err:
        # The decoder's message carries "(at line L, column C)".
        raise InputError(f"{path}: TOML syntax error: {err}") from None
    except UnicodeDecodeError as err:
        raise InputError(f"{path}: not UTF-8 text ({err.reason} at byte {err.start})") from None
    if overrides:
        data = apply_overrides(data, overrides)
    return scene_from_dict(data, source=str(path), base_dir=os.path.dirname(os.path.abspath(path)))
