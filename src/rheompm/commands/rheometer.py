"""`rheompm rheometer`: start-up or steady flow of the unified viscosity model at one material point."""
from __future__ import annotations

import os
import sys
import warnings

import numpy as np

from ..physics import materials, rheometer
from ..errors import InputError
from ..io import atomic_path

_MATERIAL_OPTIONS = ("mu", "fv", "lambda_b", "lambda_0s", "alpha", "q", "g0")


def register(sub):
    p = sub.add_parser(
        "rheometer",
        help="virtual rheometer: start-up, steady or oscillatory (SAOS) flow of the viscosity model",
        description=(
            "Integrate the homogeneous viscosity model (one material point, constant velocity gradient, "
            "stress zero at t = 0) with implicit GS4-I and write the total viscous stress to a CSV; --steady "
            "writes steady flow curves, --flow saos the moduli G', G'' of a frequency sweep. "
            "Material parameters default to the preset of --model (or --preset); explicit options override them."
        ),
        epilog="Presets: " + ", ".join(materials.PRESETS) + ". See docs/rheometer.md.",
    )
    p.add_argument("--preset", metavar="NAME", help="a named material (generic models or the paper's Table 4 rows)")
    p.add_argument("--model", choices=materials.MODELS, help="viscosity model (default: the preset's, else xpp)")
    p.add_argument("--mu", type=float, help="total zero-shear viscosity [Pa s] (xpp preset: 1)")
    p.add_argument("--fv", type=float, help="local fraction Fv in [0, 1] (xpp preset: 0.01)")
    p.add_argument("--lambda-b", type=float, help="backbone orientation relaxation time lambda_b [s] (xpp preset: 1)")
    p.add_argument("--lambda-0s", type=float, help="backbone stretch relaxation time at equilibrium lambda_0s "
                                                   "[s], paper eq. 11 (xpp preset: 0.3)")
    p.add_argument("--alpha", type=float, help="anisotropy, usually 0..1 (xpp preset: 0.1)")
    p.add_argument("--q", type=float, help="number of arms, >= 1 (xpp preset: 8)")
    p.add_argument("--g0", type=float, help="plateau modulus [Pa] (default: (1 - fv) mu / lambda_b)")
    p.add_argument("--flow", choices=rheometer.CLI_FLOWS, default="shear",
                   help="flow type (default: shear); saos: small-amplitude oscillatory shear frequency sweep")
    p.add_argument("--rate", type=float, default=1.0, help="shear or extension rate [1/s] (default: 1)")
    p.add_argument("--t-end", type=float, default=5.0, help="end time [s] (default: 5)")
    p.add_argument("--dt", type=float, default=0.01, help="time step [s] (default: 0.01)")
    p.add_argument("--rho-inf", type=float, default=0.5, help="GS4-I principal spectral radius (default: 0.5)")
    p.add_argument("--rho-inf-s", type=float, help="GS4-I spurious spectral radius (default: --rho-inf)")
    p.add_argument("--out", default="rheometer.csv", metavar="FILE.csv", help="CSV output (default: rheometer.csv)")
    p.add_argument("--plot", metavar="FILE.png", help="also draw the stress components (or flow curve) to a PNG")
    p.add_argument("--steady", action="store_true", help="sweep rates to steady state and write the flow curve")
    p.add_argument("--rates", default="0.1:1000:25", help="steady sweep start:stop:count, log-spaced (default: 0.1:1000:25)")
    p.add_argument("--tol", type=float, default=1e-6, help="steady: relative change per lambda_b (default: 1e-6)")
    p.add_argument("--t-max", type=float, help="steady: maximum time per rate [s] (default: 1000 lambda_b)")
    p.add_argument("--omegas", default="0.01:100:17",
                   help="saos: angular frequencies start:stop:count [rad/s], log-spaced (default: 0.01:100:17)")
    p.add_argument("--gamma0", type=float, default=1e-3, help="saos: strain amplitude (default: 1e-3)")
    p.add_argument("--steps-per-cycle", type=int, default=256, help="saos: time steps per cycle (default: 256)")
    p.set_defaults(func=run)


def run(args) -> int:
    overrides = {name: getattr(args, name) for name in _MATERIAL_OPTIONS}
    preset = args.preset if args.preset is not None else (None if args.model else "xpp")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        visc = materials.viscosity(preset, model=args.model, **overrides)
    for w in caught:
        print(f"rheompm rheometer: warning: {w.message}", file=sys.stderr)
    if args.flow == "saos":
        return _saos(args, visc)
    if args.steady:
        return _steady(args, visc)
    res = rheometer.startup(visc, args.flow, args.rate, args.t_end, args.dt, args.rho_inf, args.rho_inf_s)
    _write_csv(args.out, rheometer.STARTUP_COLUMNS, res)
    print(f"wrote {len(res['t'])} rows to {args.out} ({visc.model}, {args.flow}, rate {args.rate:g})")
    if args.plot:
        _plot_startup(args.plot, res, visc, args.flow, args.rate)
        print(f"wrote {args.plot}")
    return 0


def _steady(args, visc) -> int:
    rates = rheometer.parse_rates(args.rates)
    res = rheometer.steady_curve(visc, args.flow, rates, args.tol, args.t_max, args.rho_inf, args.rho_inf_s)
    columns = rheometer.STEADY_COLUMNS[args.flow]
    _write_csv(args.out, columns, res)
    for rate, t, ok, note in zip(res["rate"], res["t_steady"], res["converged"], res["note"]):
        print(f"rate {rate:10.4g}: " + (f"steady at t = {t:.4g} s" if ok else f"NOT steady: {note}"))
    print(f"wrote {len(rates)} rows to {args.out} ({visc.model}, steady {args.flow})")
    if args.plot:
        _plot_steady(args.plot, res, visc, args.flow)
        print(f"wrote {args.plot}")
    return 0


def _saos(args, visc) -> int:
    omegas = rheometer.parse_rates(args.omegas, "--omegas")
    res = rheometer.saos(visc, omegas, args.gamma0, args.steps_per_cycle, rho_inf=args.rho_inf,
                         rho_inf_s=args.rho_inf_s)
    _write_csv(args.out, rheometer.SAOS_COLUMNS, res)
    for omega, n, ok, note in zip(res["omega"], res["cycles"], res["periodic"], res["note"]):
        print(f"omega {omega:10.4g}: " + (f"periodic after {n} cycles" if ok else f"NOT periodic: {note}"))
    print(f"wrote {len(omegas)} rows to {args.out} ({visc.model}, SAOS, gamma0 {args.gamma0:g})")
    if args.plot:
        _plot_saos(args.plot, res, visc)
        print(f"wrote {args.plot}")
    return 0


def _atomic(path: str, write) -> None:
    """Write through a temporary file in the target directory, then rename (rheompm.io.atomic_path)."""
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise InputError(f"output directory {directory} does not exist")
    with atomic_path(path, suffix=os.path.splitext(path)[1]) as tmp:
        write(str(tmp))


def _write_csv(path: str, columns, data) -> None:
    table = np.column_stack([np.asarray(data[c], dtype=float) for c in columns])
    _atomic(path, lambda tmp: np.savetxt(tmp, table, delimiter=",", header=",".join(columns), comments="", fmt="%.17g"))


def _figure():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt, *plt.subplots(figsize=(6.4, 4.0), dpi=100)


def _save(plt, fig, path: str) -> None:
    fig.tight_layout()
    _atomic(path, lambda tmp: fig.savefig(tmp, format="png"))
    plt.close(fig)


def _plot_startup(path, res, visc, flow, rate) -> None:
    plt, fig, ax = _figure()
    for name in ("sxx", "syy", "szz", "sxy", "sxz", "syz"):
        if np.any(res[name] != 0):
            ax.plot(res["t"], res[name], label=name)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("total viscous stress [Pa]")
    ax.set_title(f"start-up {flow}, rate {rate:g} 1/s, {visc.model}")
    ax.grid(alpha=0.3)
    ax.legend()
    _save(plt, fig, path)


def _plot_steady(path, res, visc, flow) -> None:
    plt, fig, ax = _figure()
    names = ("eta", "psi1", "-psi2") if flow == "shear" else ("eta_e",)
    for name in names:
        y = -res[name[1:]] if name.startswith("-") else res[name]
        ok = np.isfinite(y) & (y > 0)
        if ok.any():
            ax.loglog(res["rate"][ok], y[ok], "o-", ms=3, label=name)
    ax.set_xlabel("rate [1/s]")
    ax.set_ylabel("material function")
    ax.set_title(f"steady {flow}, {visc.model}")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    _save(plt, fig, path)


def _plot_saos(path, res, visc) -> None:
    plt, fig, ax = _figure()
    dense = np.geomspace(res["omega"].min(), res["omega"].max(), 200)
    lin = rheometer.saos_linear(visc, dense)
    for name, label, colour in (("G_storage", "G'", "C0"), ("G_loss", "G''", "C1")):
        ok = np.isfinite(res[name]) & (res[name] > 0)
        ax.loglog(res["omega"][ok], res[name][ok], "o", ms=4, color=colour, label=f"{label} (integrated)")
        pos = lin[name] > 0
        ax.loglog(dense[pos], lin[name][pos], "-", lw=1, color=colour, alpha=0.6, label=f"{label} (linear limit)")
    ax.set_xlabel("angular frequency omega [rad/s]")
    ax.set_ylabel("modulus [Pa]")
    ax.set_title(f"small-amplitude oscillatory shear, {visc.model}")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    _save(plt, fig, path)

