"""GS4 parameters and update formulas, checked against classical schemes, measured convergence
orders, designed high-frequency roots and the explicit stability limit."""
import math

import numpy as np
import pytest

from rheompm.physics import gs4

RHO_PAIRS = [(1.0, 1.0), (0.5, 0.5), (0.8, 0.3), (0.0, 0.0), (0.6, 0.0)]
EXPLICIT_PAIRS = [(0.5, 0.5), (0.8, 0.3), (0.0, 0.0), (0.6, 0.0)]


def measured_order(errors, dts):
    return float(np.polyfit(np.log(dts), np.log(errors), 1)[0])


# ---- a. classical schemes recovered -------------------------------------------------------------


def test_rho_one_is_crank_nicolson_first_order():
    lam, h, n = 3.0, 0.1, 40
    out = gs4.integrate_first_order(gs4.first_order(1.0, 1.0), "linear", lam, 1.0, h, n, True)
    cn = ((1 - lam * h / 2) / (1 + lam * h / 2)) ** np.arange(n + 1)
    np.testing.assert_allclose(out[:, 1], cn, rtol=1e-12, atol=1e-14)


def newmark_trapezoidal(omega, x0, v0, h, n):
    """Independent Newmark (beta = 1/4, gamma = 1/2) for x'' = -omega^2 x."""
    x, v, a = x0, v0, -omega**2 * x0
    xs = [x]
    for _ in range(n):
        # x1 = x + h v + h^2/4 (a + a1), a1 = -omega^2 x1
        x1 = (x + h * v + h * h / 4 * a) / (1 + omega**2 * h * h / 4)
        a1 = -omega**2 * x1
        v = v + h / 2 * (a + a1)
        x, a = x1, a1
        xs.append(x)
    return np.array(xs)


def test_rho_one_is_trapezoidal_newmark_on_oscillator():
    omega, h, n = 2.0, 0.3, 60
    out = gs4.integrate_second_order(gs4.second_order(1.0, 1.0), "oscillator", omega, 0.0, 1.0, 0.5, h, n, True)
    np.testing.assert_allclose(out[:, 1], newmark_trapezoidal(omega, 1.0, 0.5, h, n), rtol=1e-11, atol=1e-13)


def test_rho_zero_is_bdf2_first_order():
    lam, h, n = 2.0, 0.05, 50
    out = gs4.integrate_first_order(gs4.first_order(0.0, 0.0), "linear", lam, 1.0, h, n, True)
    u = out[:, 1]
    # BDF2: (3/2 u_{n+1} - 2 u_n + 1/2 u_{n-1}) / h = -lam u_{n+1}, started from the GS4 values u_0, u_1.
    bdf = [u[0], u[1]]
    for _ in range(n - 1):
        bdf.append((2 * bdf[-1] - 0.5 * bdf[-2]) / (1.5 + lam * h))
    np.testing.assert_allclose(u, bdf, rtol=1e-12, atol=1e-14)


# ---- b. measured convergence order --------------------------------------------------------------

FIRST_ORDER_EXACT = {
    "linear": lambda t, lam: math.exp(-lam * t),
    "logistic": lambda t, lam: 1.0 / (1.0 + 9.0 * math.exp(-lam * t)),  # u0 = 0.1
}


@pytest.mark.parametrize("problem", ["linear", "logistic"])
@pytest.mark.parametrize("implicit", [True, False])
@pytest.mark.parametrize("rho,rho_s", RHO_PAIRS)
def test_first_order_convergence_is_second_order(problem, implicit, rho, rho_s):
    if not implicit and (rho, rho_s) == (1.0, 1.0):
        pytest.skip("explicit GS4-I at rho_inf = rho_inf_s = 1 has a neutral rate root (see the roots test)")
    lam, T = 1.5, 2.0
    u0 = 1.0 if problem == "linear" else 0.1
    p = gs4.first_order(rho, rho_s)
    dts, errs = [], []
    for n in (200, 400, 800, 1600):
        out = gs4.integrate_first_order(p, problem, lam, u0, T / n, n, implicit)
        dts.append(T / n)
        errs.append(abs(out[-1, 1] - FIRST_ORDER_EXACT[problem](T, lam)))
    assert measured_order(errs, dts) >= 1.95


@pytest.mark.parametrize("implicit", [True, False])
def test_backward_euler_first_order_is_first_order(implicit):
    lam, T = 1.5, 2.0
    dts, errs = [], []
    for n in (40, 80, 160, 320):
        out = gs4.integrate_first_order(gs4.backward_euler_first(), "linear", lam, 1.0, T / n, n, implicit)
        dts.append(T / n)
        errs.append(abs(out[-1, 1] - math.exp(-lam * T)))
    assert 0.9 <= measured_order(errs, dts) <= 1.1


def oscillator_exact(t, omega, zeta, x0, v0):
    wd = omega * math.sqrt(1 - zeta**2)
    c1 = x0
    c2 = (v0 + zeta * omega * x0) / wd
    return math.exp(-zeta * omega * t) * (c1 * math.cos(wd * t) + c2 * math.sin(wd * t))


def second_order_final(p, problem, zeta, n, implicit, T=3.0, omega=2.0):
    out = gs4.integrate_second_order(p, problem, omega, zeta, 1.0, 0.0, T / n, n, implicit)
    return out[-1]


@pytest.mark.parametrize("problem", ["oscillator", "pendulum"])
@pytest.mark.parametrize("implicit", [True, False])
@pytest.mark.parametrize("design", ["designed", "paper"])
@pytest.mark.parametrize("rho,rho_s", RHO_PAIRS)
def test_second_order_convergence_is_second_order(problem, implicit, design, rho, rho_s):
    if not implicit and (rho, rho_s) == (1.0, 1.0):
        pytest.skip("rho_inf = rho_inf_s = 1 is unstable in explicit form (see the stability test)")
    zeta, T, omega = 0.1, 3.0, 2.0
    p = gs4.second_order(rho, rho_s, design)
    if problem == "oscillator":
        ref = (oscillator_exact(T, omega, zeta, 1.0, 0.0),)
    else:
        ref = (second_order_final(gs4.second_order(0.5, 0.5), problem, zeta, 40000, True)[1],)
    dts, errs = [], []
    for n in (100, 200, 400, 800):
        dts.append(T / n)
        errs.append(abs(second_order_final(p, problem, zeta, n, implicit)[1] - ref[0]))
    assert measured_order(errs, dts) >= 1.95


@pytest.mark.parametrize(
    "params", [gs4.backward_euler_second(), gs4.symplectic_euler()], ids=["backward-euler", "symplectic-euler"]
)
def test_first_order_baselines_are_first_order(params):
    T, omega, zeta = 3.0, 2.0, 0.1
    implicit = params.W1 == 1.0
    dts, errs = [], []
    for n in (200, 400, 800, 1600):
        dts.append(T / n)
        errs.append(abs(second_order_final(params, "oscillator", zeta, n, implicit)[1] - oscillator_exact(T, omega, zeta, 1.0, 0.0)))
    assert 0.85 <= measured_order(errs, dts) <= 1.15


# ---- c. high-frequency roots --------------------------------------------------------------------


# Characteristic polynomials are compared instead of eigenvalues: the designed roots can be
# repeated (rho_inf = rho_inf_s), where eigenvalues of a defective matrix are ill-conditioned.


@pytest.mark.parametrize("rho,rho_s", RHO_PAIRS)
def test_first_order_high_frequency_roots(rho, rho_s):
    A = gs4.amplification_first_order(gs4.first_order(rho, rho_s), 1e9)
    np.testing.assert_allclose(np.poly(A), np.poly([-rho, -rho_s]), atol=1e-7)


@pytest.mark.parametrize("rho,rho_s", RHO_PAIRS)
def test_designed_second_order_high_frequency_roots(rho, rho_s):
    A = gs4.amplification_second_order(gs4.second_order(rho, rho_s, "designed"), 1e7)
    np.testing.assert_allclose(np.poly(A), np.poly([-rho, -rho, -rho_s]), atol=1e-6)


def test_explicit_first_order_rho_one_has_neutral_rate_root():
    A = gs4.amplification_first_order(gs4.first_order(1.0, 1.0), 1e-3, implicit=False)
    assert gs4.spectral_radius(A) >= 1.0 - 1e-12


@pytest.mark.parametrize("rho,rho_s", [(0.5, 0.5), (0.0, 0.0), (0.8, 0.3)])
def test_paper_eq46_on_second_order_keeps_a_root_at_one(rho, rho_s):
    """Eq. (46) is a first-order design: used on (x, v, a) it leaves one undamped root."""
    A = gs4.amplification_second_order(gs4.second_order(rho, rho_s, "paper"), 1e6)
    moduli = sorted(np.abs(np.linalg.eigvals(A)))
    assert moduli[-1] == pytest.approx(1.0, abs=1e-4)
    np.testing.assert_allclose(moduli[:2], sorted([rho, rho_s]), atol=1e-4)


@pytest.mark.parametrize("rho,rho_s", [(0.5, 0.5), (0.8, 0.3)])
def test_paper_eq46_typo_lambda3(rho, rho_s):
    """lambda3 = 1/lambda5 (as printed) against lambda3 = lambda5/2 (what we use). lambda3 is Newmark's beta,
    which does not enter the order conditions (gamma does): the printed value is still second order on a
    smooth problem at small steps, with a much larger error. What it breaks is stability: as omega dt -> oo
    one root grows far beyond 1 (the implicit form is no longer unconditionally stable) and the explicit
    stability limit halves. (docs/derivations.md, "Typo in eq. (46)", corrected from "first order".)"""
    p = gs4.second_order(rho, rho_s, "paper")
    assert p.l3 == pytest.approx(p.l5 / 2)
    printed = gs4._gs4._with_l3(p, 1.0 / p.l5)
    T, omega, zeta = 3.0, 2.0, 0.1
    orders, finest = {}, {}
    for name, q in (("printed", printed), ("used", p)):
        dts, errs = [], []
        for n in (100, 200, 400, 800):
            dts.append(T / n)
            errs.append(abs(second_order_final(q, "oscillator", zeta, n, True)[1] - oscillator_exact(T, omega, zeta, 1.0, 0.0)))
        orders[name], finest[name] = measured_order(errs, dts), errs[-1]
    assert orders["used"] >= 1.95 and orders["printed"] >= 1.95, orders
    assert finest["printed"] > 5 * finest["used"], finest
    stiff = lambda q: gs4.spectral_radius(gs4.amplification_second_order(q, 1e6))  # noqa: E731
    assert stiff(p) <= 1 + 1e-6 and stiff(printed) > 2.0
    limit = lambda q: gs4._first_unstable(  # noqa: E731
        lambda h: gs4.spectral_radius(gs4.amplification_second_order(q, h, implicit=False)))
    assert limit(printed) < 0.6 * limit(p)


# ---- d. explicit stability limit ----------------------------------------------------------------


def test_explicit_limit_paper_values():
    assert gs4.explicit_stability_limit(0.5, 0.5, "paper") == pytest.approx(math.sqrt(1.5), abs=1e-6)
    assert gs4.explicit_stability_limit(0.0, 0.0, "paper") == pytest.approx(math.sqrt(2.0), abs=1e-6)
    assert gs4.explicit_stability_limit(1.0, 1.0, "paper") == 0.0
    assert gs4.explicit_stability_limit(1.0, 1.0, "designed") == 0.0
    assert gs4.symplectic_euler_stability_limit() == pytest.approx(2.0, abs=1e-6)


@pytest.mark.parametrize("design", ["designed", "paper"])
@pytest.mark.parametrize("rho,rho_s", EXPLICIT_PAIRS)
def test_explicit_limit_separates_bounded_from_growing(design, rho, rho_s):
    """The C++ stepper stays bounded just below the computed limit and grows just above it."""
    c = gs4.explicit_stability_limit(rho, rho_s, design)
    assert 0.5 < c < 2.0
    p = gs4.second_order(rho, rho_s, design)
    omega, n = 1.0, 4000
    below = gs4.integrate_second_order(p, "oscillator", omega, 0.0, 1.0, 0.0, 0.98 * c, n, False)
    above = gs4.integrate_second_order(p, "oscillator", omega, 0.0, 1.0, 0.0, 1.02 * c, n, False)
    assert np.max(np.abs(below[:, 1])) < 10.0
    assert np.max(np.abs(above[:, 1])) > 1e3


def test_invalid_rho_rejected():
    with pytest.raises(ValueError, match="rho_inf_s"):
        gs4.second_order(0.3, 0.5)
    with pytest.raises(ValueError, match="design"):
        gs4.second_order(0.5, 0.5, "magic")


def test_explicit_damping_and_relaxation_limits():
    # Symplectic / forward Euler: kappa dt < 2 and lambda dt < 2 (classical results).
    assert gs4.explicit_damping_limit(gs4.symplectic_euler()) == pytest.approx(2.0, abs=1e-6)
    assert gs4.explicit_relaxation_limit(gs4.forward_euler_first()) == pytest.approx(2.0, abs=1e-6)
    for rho in (0.0, 0.5, 0.8):
        damping = gs4.explicit_damping_limit(gs4.second_order(rho, rho))
        relax = gs4.explicit_relaxation_limit(gs4.first_order(rho, rho))
        p = gs4.first_order(rho, rho)
        # just below the relaxation limit the C++ stepper decays, just above it grows
        below = gs4.integrate_first_order(p, "linear", 1.0, 1.0, 0.98 * relax, 3000, False)
        above = gs4.integrate_first_order(p, "linear", 1.0, 1.0, 1.02 * relax, 3000, False)
        assert abs(below[-1, 1]) < 1e-3 and abs(above[-1, 1]) > 1e3
        assert 0.3 < damping < 2.0
