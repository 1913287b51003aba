"""`rheompm fit DATA.csv [...] --model M --out DIR`: fit the viscosity model to measured rheology."""
from __future__ import annotations

import re
from pathlib import Path

from ..errors import InputError
from ..fit import MODELS, TEST_TYPES, ParameterSpace, fit, read_dataset
from ..fit.report import write_outputs

_NAME = re.compile(r"[A-Za-z0-9_.-]+\Z")


def register(sub):
    types = "; ".join(f"{t.name}: {','.join(t.required)}" + (f" [+{','.join(t.optional)}]" if t.optional else "")
                      for t in TEST_TYPES)
    p = sub.add_parser(
        "fit", help="fit the viscosity model's parameters to measured rheology CSV files",
        description="Fit mu, fv, lambda_b, lambda_0s, alpha, q of the unified model (weighted least squares on "
                    "log quantities, several starts) to rheometer data, one test type per CSV recognised from "
                    f"its header row (SI units): {types}. Writes DIR/fit.json (parameters, 95 % intervals, "
                    "correlations, identifiability), DIR/material.toml (a [[materials]] block for a scene) and "
                    "one residual plot per file. See docs/rheometer.md.",
    )
    p.add_argument("data", nargs="+", metavar="DATA.csv", help="measured data, one test type per file")
    p.add_argument("--model", choices=MODELS, default="xpp", help="model to fit (default: xpp)")
    p.add_argument("--fix", action="append", default=[], metavar="NAME=VALUE",
                   help="hold a parameter at a value, e.g. --fix q=8 (repeatable)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created)")
    p.add_argument("--starts", type=int, default=6, help="number of starting points (default: 6)")
    p.add_argument("--intervals", choices=("profile", "wald"), default="profile",
                   help="95 %% intervals from the profile likelihood (default) or linearised at the best fit "
                        "(wald: quicker, too narrow where the model is far from linear in a parameter)")
    p.add_argument("--seed", type=int, default=0, help="seed of the starting points after the first (default: 0)")
    p.add_argument("--name", default="fitted", help="material name in material.toml (default: fitted)")
    p.add_argument("--density", type=float, default=1000.0, help="density written to material.toml [kg/m^3] "
                                                                   "(not fitted; default: 1000)")
    p.add_argument("--sound-speed", type=float, default=10.0, help="sound_speed written to material.toml [m/s] "
                                                                     "(not fitted; default: 10)")
    p.set_defaults(func=main)


def parse_fixes(items: list[str]) -> dict[str, float]:
    fixed = {}
    for item in items:
        name, sep, text = item.partition("=")
        try:
            if not sep:
                raise ValueError
            fixed[name.strip()] = float(text)
        except ValueError:
            raise InputError(f"--fix {item!r}: expected NAME=VALUE with a number, e.g. --fix q=8") from None
    return fixed


def main(args) -> int:
    if args.starts < 1:
        raise InputError(f"--starts {args.starts}: need at least 1")
    if not _NAME.match(args.name):
        raise InputError(f"--name {args.name!r}: use letters, digits, '_', '-', '.'")
    for label, value in (("--density", args.density), ("--sound-speed", args.sound_speed)):
        if not value > 0:
            raise InputError(f"{label} {value:g}: must be > 0")
    space = ParameterSpace(args.model, parse_fixes(args.fix))
    datasets = [read_dataset(path) for path in args.data]
    for ds in datasets:
        print(f"{ds.path}: {ds.type.name}, {len(ds.lines)} rows ({', '.join(ds.measured())})")
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError(f"cannot create the output directory {out}: {err.strerror}") from None
    res = fit(datasets, space, starts=args.starts, seed=args.seed, interval_method=args.intervals)
    print(f"{args.model} fit, {len(res.starts)} starts, {res.dof} degrees of freedom, {args.intervals} intervals:")
    for name in space.free:
        iv = res.intervals.get(name)
        if name in res.not_identifiable:
            print(f"  {name:10s} NOT IDENTIFIABLE: {res.not_identifiable[name]}")
        else:
            print(f"  {name:10s} {res.values[name]:.6g}   95 % [{iv[0]:.4g}, {iv[1]:.4g}]")
    for name, value in space.fixed.items():
        print(f"  {name:10s} {value:g} (fixed)")
    for (f, c), rms in res.rms.items():
        print(f"  rms log residual {f}:{c} = {rms:.3g}")
    files = [str(p) for p in args.data]
    written = write_outputs(out, res, datasets, files, args.name, args.density, args.sound_speed)
    print(f"wrote {', '.join(p.name for p in written)} to {out}/")
    return 0
