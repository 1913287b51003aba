"""Viscosity material parameters of the unified model (paper sec. 4.4, Verbeeten's XPP form).

``Viscosity`` is validated in one place (``__post_init__``); ``viscosity(preset, **overrides)`` resolves a
named preset (the generic models and the materials of the paper's Table 4) and is the entry point the CLI
and scene files use. Derivation, the G0 rule and the Table 4 notes: docs/derivations.md.
"""
from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass

from .._core import viscosity as _core
from ..errors import InputError

MODELS = ("newtonian", "oldroyd-b", "ucm", "xpp")
_MODEL_CODES = {
    "newtonian": _core.NEWTONIAN,
    "oldroyd-b": _core.OLDROYD_B,
    "ucm": _core.UCM,
    "xpp": _core.XPP,
}
#: Parameters each model reads besides mu and fv; the others are N/A (None).
_USES = {
    "newtonian": (),
    "oldroyd-b": ("lambda_b", "g0"),
    "ucm": ("lambda_b", "g0"),
    "xpp": ("lambda_b", "lambda_0s", "alpha", "q", "g0"),
}
#: Relative mismatch above which a given G0 is reported as disagreeing with (1 - Fv) mu / lambda_b.
G0_RULE_TOLERANCE = 5e-3


def g0_rule(mu: float, fv: float, lambda_b: float) -> float:
    """Plateau modulus that gives the non-local part the zero-shear viscosity (1 - Fv) mu."""
    return (1.0 - fv) * mu / lambda_b


@dataclass(frozen=True)
class Viscosity:
    """Unified viscosity parameters; polymer parameters a model does not use are None (N/A)."""

    model: str = "newtonian"
    mu: float = 1.0  # total zero-shear viscosity [Pa s]
    fv: float = 1.0  # local fraction Fv in [0, 1]
    lambda_b: float | None = None  # backbone orientation relaxation time [s]
    lambda_0s: float | None = None  # backbone stretch relaxation time at equilibrium [s]
    alpha: float | None = None  # anisotropy (Verbeeten: 0 <= alpha <= 1)
    q: float | None = None  # number of arms, q >= 1; nu = 2 / q
    g0: float | None = None  # plateau modulus [Pa]; default (1 - Fv) mu / lambda_b

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise InputError(f"viscosity model must be one of {', '.join(MODELS)}, got {self.model!r}")
        uses = _USES[self.model]
        for name in ("lambda_b", "lambda_0s", "alpha", "q", "g0"):
            if getattr(self, name) is not None and name not in uses:
                warnings.warn(f"viscosity: {name} is not used by the {self.model} model and is ignored", stacklevel=4)
                object.__setattr__(self, name, None)
        for name in ("mu", "fv", *uses):
            value = getattr(self, name)
            if value is not None and not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise InputError(f"viscosity: {name} must be a finite number, got {value!r}")
        _require(self.mu >= 0, "mu", self.mu, "mu >= 0")
        _require(0 <= self.fv <= 1, "fv", self.fv, "0 <= fv <= 1")
        if self.model == "newtonian":
            _require(self.fv == 1, "fv", self.fv, "fv = 1 for the newtonian model (use oldroyd-b for 0 < fv < 1)")
            return
        if self.model == "ucm":
            _require(self.fv == 0, "fv", self.fv, "fv = 0 for the ucm model (use oldroyd-b for 0 < fv < 1)")
        for name in ("lambda_b",) + (("lambda_0s", "q", "alpha") if self.model == "xpp" else ()):
            if getattr(self, name) is None:
                raise InputError(f"viscosity: the {self.model} model needs {name}")
        _require(self.lambda_b > 0, "lambda_b", self.lambda_b, "lambda_b > 0")
        if self.model == "xpp":
            _require(self.lambda_0s > 0, "lambda_0s", self.lambda_0s, "lambda_0s > 0")
            _require(self.q >= 1, "q", self.q, "q >= 1 (number of arms)")
            _require(self.alpha >= 0, "alpha", self.alpha, "alpha >= 0 (Verbeeten et al. 2001: 0 <= alpha <= 1)")
            if self.alpha > 1:
                warnings.warn(
                    f"viscosity: alpha = {self.alpha:g} is outside the usual XPP range 0 <= alpha <= 1 "
                    "(accepted; the paper's Table 4 uses alpha = 100)",
                    stacklevel=4,
                )
        rule = g0_rule(self.mu, self.fv, self.lambda_b)
        if self.g0 is None:
            object.__setattr__(self, "g0", rule)
        elif abs(self.g0 - rule) > G0_RULE_TOLERANCE * abs(rule):
            warnings.warn(
                f"viscosity: g0 = {self.g0:g} disagrees with (1 - fv) mu / lambda_b = {rule:g}; "
                "the non-local zero-shear viscosity is then g0 lambda_b, not (1 - fv) mu",
                stacklevel=4,
            )
        if self.fv < 1:
            _require(self.g0 > 0, "g0", self.g0, "g0 > 0 when fv < 1 (mu > 0 makes the default g0 positive)")

    @property
    def has_nonlocal_stress(self) -> bool:
        return self.model != "newtonian" and self.fv < 1

    @property
    def relaxation_time(self) -> float:
        """Longest relaxation time lambda_b (0 without non-local stress)."""
        return self.lambda_b if self.has_nonlocal_stress else 0.0

    def replace(self, **changes) -> Viscosity:
        return dataclasses.replace(self, **changes)

    def to_params(self) -> _core.Params:
        """The C++ ``ViscosityParams``; parameters the model does not use (N/A) are passed as 0."""
        p = _core.Params()
        p.model = _MODEL_CODES[self.model]
        p.mu, p.fv = float(self.mu), float(self.fv)
        for name in ("lambda_b", "lambda_0s", "alpha", "q", "g0"):
            value = getattr(self, name)
            setattr(p, name, 0.0 if value is None else float(value))
        return p


def _require(ok: bool, name: str, value, allowed: str) -> None:
    if not ok:
        raise InputError(f"viscosity: {name} = {value!r} is out of range, need {allowed}")


def _table4(fv, lambda_b, lambda_0s, mu, alpha, q) -> dict:
    if fv == 1:  # Table 4: the polymer parameters are N/A for the Newtonian rows
        return {"model": "newtonian", "mu": mu, "fv": 1.0}
    return {"model": "xpp", "mu": mu, "fv": fv, "lambda_b": lambda_b, "lambda_0s": lambda_0s, "alpha": alpha, "q": q}


#: Named parameter sets. The Table 4 rows take F_v, lambda_b, lambda_0s, mu, alpha and Q as printed and G0
#: from the rule (1 - Fv) mu / lambda_b; see docs/derivations.md for the rows where the printed G0 differs.
PRESETS: dict[str, dict] = {
    "newtonian": {"model": "newtonian", "mu": 1.0, "fv": 1.0},
    "oldroyd-b": {"model": "oldroyd-b", "mu": 1.0, "fv": 0.1, "lambda_b": 1.0},
    "ucm": {"model": "ucm", "mu": 1.0, "fv": 0.0, "lambda_b": 1.0},
    "xpp": {"model": "xpp", "mu": 1.0, "fv": 0.01, "lambda_b": 1.0, "lambda_0s": 0.3, "alpha": 0.1, "q": 8.0},
    "cube-impact-1": _table4(1, None, None, 4.9, None, None),
    "cube-impact-2": _table4(0.01, 0.98, 0.8820, 4.9, 100, 8),
    "cube-impact-3": _table4(0.01, 0.098, 0.0882, 4.9, 100, 8),
    "cube-impact-4": _table4(0.01, 0.0098, 0.0088, 4.9, 100, 8),
    "ball-impact": _table4(0.01, 0.0098, 0.0088, 4.9, 100, 8),
    "bunny-impact": _table4(0.01, 0.613, 0.0551, 306.25, 1, 8),
    "coiling-1": _table4(1, None, None, 61.25, None, None),
    "coiling-2": _table4(0.02, 12.25, 12.25, 3063, 0, 16),
    "coiling-3": _table4(0.02, 12.25, 11.025, 3063, 1, 16),
    "buckling-1": _table4(1, None, None, 30.625, None, None),
    "buckling-2": _table4(0.01, 3.0625, 2.7563, 3063, 0.01, 16),
    "hourglass-1": _table4(1, None, None, 0.49, None, None),
    "hourglass-2": _table4(0.01, 1.96, 1.764, 49, 1, 16),
    # Table 4 prints no mu for "Bunny piling": these are the Newtonian ketchup bunnies that the
    # "Stamping bunny" row (sec. 7.5, the same pile stamped afterwards) gives mu = 1.225.
    "bunny-piling": _table4(1, None, None, 1.225, None, None),
    "stamping-bunny": _table4(1, None, None, 1.225, None, None),
    "bunny-melting-1": _table4(1, None, None, 0.0, None, None),
    "bunny-melting-2": _table4(1, None, None, 39.2, None, None),
    "3d-printing": _table4(0.5, 39.2, 39.2, 1.96, 0, 1),
}

#: The G0 column of Table 4 as printed (None for N/A), kept to document and test the G0 rule.
TABLE4_PRINTED_G0: dict[str, float | None] = {
    "cube-impact-1": None, "cube-impact-2": 4.95, "cube-impact-3": 49.5, "cube-impact-4": 495.0,
    "ball-impact": 495.0, "bunny-impact": 4950.0, "coiling-1": None, "coiling-2": 245.0, "coiling-3": 245.0,
    "buckling-1": None, "buckling-2": 990.0, "hourglass-1": None, "hourglass-2": 24.75, "bunny-piling": None,
    "stamping-bunny": None, "bunny-melting-1": None, "bunny-melting-2": None, "3d-printing": 0.0,
}  # fmt: skip

_FIELDS = tuple(f.name for f in dataclasses.fields(Viscosity))


def viscosity(preset: str | None = None, **overrides) -> Viscosity:
    """Resolve ``preset`` (a name in PRESETS; default: the preset named by ``model``, else newtonian),
    apply ``overrides`` (Viscosity fields; None means "not given") and validate.

    Raises InputError naming the field, its value and the allowed range; warns for accepted oddities
    (alpha > 1, a g0 that disagrees with the G0 rule, parameters the model ignores).
    """
    overrides = {k: v for k, v in overrides.items() if v is not None}
    unknown = sorted(set(overrides) - set(_FIELDS))
    if unknown:
        raise InputError(f"viscosity: unknown parameter(s) {', '.join(unknown)}; known: {', '.join(_FIELDS)}")
    name = preset if preset is not None else overrides.get("model", "newtonian")
    if name not in PRESETS:
        raise InputError(f"viscosity: unknown preset {name!r}; known: {', '.join(PRESETS)}")
    base = dict(PRESETS[name])
    new_model = overrides.get("model", base["model"])
    if new_model != base["model"]:
        # Switching model keeps the preset's mu, its fv where the new model allows any, and the
        # parameters the new model reads.
        keep = ("mu", "fv") if new_model in ("oldroyd-b", "xpp") and base["model"] != "newtonian" else ("mu",)
        carried = {k: v for k, v in base.items() if k in keep or k in _USES.get(new_model, ())}
        base = {**PRESETS.get(new_model, {}), **carried}
    return Viscosity(**{**base, **overrides})
