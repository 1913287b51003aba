"""The variants of a sweep: the product of the --vary value lists, named after the varied values."""
from __future__ import annotations

import itertools
import re
from dataclasses import dataclass

import tomli_w

from ..commands.run import parse_settings
from ..errors import InputError
from ..io.tomlread import tomllib

_UNSAFE = re.compile(r"[^A-Za-z0-9._=+-]+")


@dataclass(frozen=True)
class Variant:
    name: str  # directory name under the sweep's DIR
    varied: dict  # dotted path -> value of this variant
    overrides: dict  # --set values, then the varied ones

    def set_arguments(self) -> list[str]:
        """--set PATH=VALUE arguments of `rheompm run` giving this variant's overrides (VALUE as TOML)."""
        out = []
        for path, value in self.overrides.items():
            out += ["--set", f"{path}={toml_value(value)}"]
        return out


def toml_value(value) -> str:
    """One-line TOML for a value (arrays and tables inline)."""
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{tomli_w.dumps({k: 0}).split('=')[0].strip()} = {toml_value(v)}"
                               for k, v in value.items()) + "}"
    return tomli_w.dumps({"v": value}).split("=", 1)[1].strip()


def parse_vary(item: str) -> tuple[str, list]:
    """'PATH=V1,V2,...' -> (PATH, values). The list is read as TOML (so arrays and quoted strings work:
    bodies.0.velocity=[0,-1,0],[0,-2,0]); failing that, each comma-separated item as `--set` reads it."""
    path, sep, text = item.partition("=")
    path = path.strip()
    if not sep or not path or not text.strip():
        raise InputError(f"--vary {item!r}: expected PATH=V1,V2,..., e.g. --vary materials.0.mu=1,2,4")
    try:
        values = tomllib.loads(f"v = [{text}]")["v"]
    except tomllib.TOMLDecodeError:
        values = [parse_settings([f"{path}={part}"])[path] for part in text.split(",")]
    if not values:
        raise InputError(f"--vary {item!r}: no values")
    if len({toml_value(v) for v in values}) != len(values):
        raise InputError(f"--vary {item!r}: a value is repeated")
    return path, values


def plan_variants(vary: list[tuple[str, list]], settings: dict) -> list[Variant]:
    """Every combination of the varied values (the first --vary changes slowest)."""
    paths = [p for p, _ in vary]
    if len(set(paths)) != len(paths):
        raise InputError(f"--vary names a path twice: {', '.join(sorted(p for p in paths if paths.count(p) > 1))}")
    both = sorted(set(paths) & set(settings))
    if both:
        raise InputError(f"{', '.join(both)} is given by both --vary and --set")
    leaves = [p.split(".")[-1] for p in paths]
    labels = [leaf if leaves.count(leaf) == 1 else p for p, leaf in zip(paths, leaves)]
    variants, used = [], set()
    for combo in itertools.product(*[values for _, values in vary]):
        name = "_".join(f"{label}={_label(v)}" for label, v in zip(labels, combo))
        name = _UNSAFE.sub("_", name)[:200] or "variant"
        unique, k = name, 1
        while unique in used:
            k += 1
            unique = f"{name}_{k}"
        used.add(unique)
        varied = dict(zip(paths, combo))
        variants.append(Variant(unique, varied, {**settings, **varied}))
    return variants


def _label(value) -> str:
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, list):
        return "x".join(_label(v) for v in value)
    return str(value)
