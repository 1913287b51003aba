"""C-F heat transfer on the grid (rheompm.physics.heat): the step against an independent scipy direct solve for
each boundary condition, the multigrid-CG convergence, the Fourier slab against the analytic solution
with measured time order, the Cattaneo/C-F single mode against the roots of its characteristic
equation, and heat conservation. Derivation: docs/derivations.md, "Non-Fourier (C-F) heat transfer"."""
import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from rheompm.physics import gs4
from rheompm.errors import InputError, SimulationError
from rheompm.physics.heat import HeatSolver
from rheompm.simulation import set_threads


def measured_order(errors, dts):
    return float(np.polyfit(np.log(dts), np.log(errors), 1)[0])


# ---- independent reference: the same discretization assembled as a sparse matrix ---------------


def _faces(s, axis):
    """Slices (low node, high node) of the faces along axis, and the face properties."""
    lo = [slice(None)] * 3
    hi = [slice(None)] * 3
    lo[axis], hi[axis] = slice(None, -1), slice(1, None)
    lo, hi = tuple(lo), tuple(hi)
    act = s.active.astype(bool)
    both = act[lo] & act[hi]
    k1, k2 = s.k[lo], s.k[hi]
    with np.errstate(invalid="ignore", divide="ignore"):
        kf = np.where(k1 + k2 > 0, 2 * k1 * k2 / (k1 + k2), 0.0)
    fill = 2 * s.fill[lo] * s.fill[hi] / (s.fill[lo] + s.fill[hi])
    return lo, hi, both, kf, 0.5 * (s.ft[lo] + s.ft[hi]), 0.5 * (s.tau[lo] + s.tau[hi]), fill


def reference_step(s, dt):
    """One GS4-I step of docs/derivations.md written out with numpy and solved with scipy spsolve.
    Returns (T, T_rate, q, q_rate) after the step; does not touch the solver."""
    p, h = s.params, s.h
    b, pr = p.W2L5 * dt, p.W1L4 * dt
    act = s.active.astype(bool)
    free = act & ~s.fixed.astype(bool)
    T, Tr = s.T.copy(), np.where(free, s.T_rate, 0.0)
    q, qr = s.q.copy(), s.q_rate.copy()
    Tp = np.where(act, T + pr * Tr, 0.0)
    n = T.size
    index = np.arange(n).reshape(T.shape)
    diag = np.where(act, s.rho_c * p.W1L6 + b * s.h_conv / h, 0.0)
    div = np.zeros(T.shape)
    rows, cols, vals = [], [], []
    faces = []
    for axis in range(3):
        if T.shape[axis] == 1:
            faces.append(None)
            continue
        lo, hi, both, kf, ftf, tauf, fill = _faces(s, axis)
        a = tauf * p.W1L6 + b
        # The face passes its fill times the material's fluxes (local and q_NL alike).
        keff = np.where(both, fill * kf * (ftf + (1 - ftf) * b / a), 0.0)
        qp = q[lo + (axis,)] + pr * qr[lo + (axis,)]
        qstar = np.where(both, fill * tauf * (p.W1L6 * qp - b * qr[lo + (axis,)]) / a, 0.0)
        flux = -keff * (Tp[hi] - Tp[lo]) / h + qstar
        div[lo] += flux / h
        div[hi] -= flux / h
        w = b * keff / h**2
        diag[lo] += w
        diag[hi] += w
        ff = both & free[lo] & free[hi]
        i, j = index[lo][ff], index[hi][ff]
        rows += [i, j]
        cols += [j, i]
        vals += [-w[ff], -w[ff]]
        faces.append((lo, hi, both, kf, ftf, tauf, a, qp))
    rhs = -s.rho_c * Tr + s.source - div - s.h_conv / h * (Tp - s.T_amb)
    fi = index[free]
    rows.append(fi)
    cols.append(fi)
    vals.append(diag[free])
    A = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
    A = A[fi][:, fi]
    dT = np.zeros(T.shape)
    dT[free] = spla.spsolve(A.tocsc(), rhs[free])
    Tt = Tp + b * dT
    T_new = np.where(free, T + p.l4 * dt * Tr + p.l5 * dt * dT, T)
    q_new, qr_new = np.zeros_like(q), np.zeros_like(qr)
    for axis, f in enumerate(faces):
        if f is None:
            continue
        lo, hi, both, kf, ftf, tauf, a, qp = f
        dq = (-kf * (1 - ftf) * (Tt[hi] - Tt[lo]) / h - qp - tauf * qr[lo + (axis,)]) / a
        q_new[lo + (axis,)] = np.where(both, q[lo + (axis,)] + p.l4 * dt * qr[lo + (axis,)] + p.l5 * dt * dq, 0)
        qr_new[lo + (axis,)] = np.where(both, qr[lo + (axis,)] + dq, 0)
    return T_new, np.where(free, Tr + dT, 0.0), q_new, qr_new


def random_blob(shape, seed, *, ft=None, tau=None):
    """A solver on an irregular active region with random material, state and sources."""
    rng = np.random.default_rng(seed)
    s = HeatSolver(shape, 0.1, tol=1e-13, max_iter=500)
    g = [np.linspace(-1, 1, n) for n in shape]
    X, Y, Z = np.meshgrid(*g, indexing="ij")
    s.active[...] = X**2 + Y**2 + 0.7 * Z**2 + 0.3 * np.sin(3 * X) < 0.9
    s.set_material(
        rho_c=rng.uniform(0.5, 2.0, shape),
        k=rng.uniform(0.2, 3.0, shape),
        ft=rng.uniform(0, 1, shape) if ft is None else ft,
        tau=rng.uniform(0.0, 0.2, shape) if tau is None else tau,
    )
    s.T[...] = rng.normal(size=shape)
    s.q[...] = rng.normal(size=shape + (3,))
    s.source[...] = rng.normal(size=shape)
    s.fill[...] = rng.uniform(0.2, 1.0, shape)
    s.init_rates()
    s.T_rate[...] += 0.1 * rng.normal(size=shape)  # an arbitrary (not only consistent) old rate
    s.q_rate[...] += 0.1 * rng.normal(size=shape + (3,))
    return s


def _set_dirichlet(s):
    s.active[:, :, 0] = 1
    s.fixed[:, :, 0] = 1  # a hot pan under the blob
    s.T[:, :, 0] = 2.0


def _set_convective(s):
    s.mark_convective(3.0, 0.5, walls=("z+", "x-"), free_surface=True)


@pytest.mark.parametrize("bc", ["insulated", "dirichlet", "convective"])
def test_step_matches_scipy_direct_solve(bc):
    s = random_blob((11, 9, 8), seed=1)
    if bc == "dirichlet":
        _set_dirichlet(s)
    if bc == "convective":
        _set_convective(s)
    s.params = gs4.first_order(0.8, 0.3)
    ref = reference_step(s, 0.05)
    info = s.step(0.05)
    assert info.residual < 1e-12
    for got, want in zip((s.T, s.T_rate, s.q, s.q_rate), ref):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-8 * np.abs(want).max())


def test_solve_matches_scipy_on_the_assembled_operator():
    s = random_blob((9, 10, 7), seed=2)
    _set_dirichlet(s)
    _set_convective(s)
    s.prepare(0.2)
    n = s.T.size
    A = np.column_stack([s.apply(e) for e in np.eye(n)])  # the matrix-free operator, column by column
    free = (s.active.astype(bool) & ~s.fixed.astype(bool)).ravel()
    Af = A[np.ix_(free, free)]
    np.testing.assert_allclose(Af, Af.T, atol=1e-12 * np.abs(Af).max())  # symmetric (CG needs it)
    b = s.rhs()
    x, iters, res, ok = s.solve(b)
    direct = spla.spsolve(sp.csc_matrix(Af), b[free])
    assert ok and res < 1e-12
    np.testing.assert_allclose(x[free], direct, rtol=0, atol=1e-8 * np.abs(direct).max())


# ---- multigrid-preconditioned CG ---------------------------------------------------------------


def pan_blob(n, dt):
    """A sphere on a hot pan with a 10x conductivity jump and a convective free surface."""
    s = HeatSolver((n, n, n), 1.0 / n)
    g = (np.arange(n) + 0.5) / n
    X, Y, Z = np.meshgrid(g, g, g, indexing="ij")
    s.active[...] = (X - 0.5) ** 2 + (Y - 0.5) ** 2 + (Z - 0.5) ** 2 < 0.2
    s.fixed[...] = s.active & (Z < 0.2)
    s.T[...] = np.where(s.fixed, 1.0, 0.0)
    s.set_material(rho_c=1, k=np.where(X < 0.5, 1.0, 10.0), ft=0.5, tau=0.01)
    s.mark_convective(5.0, 0.0, free_surface=True)
    s.init_rates()
    s.step(dt)
    return s


def test_mg_pcg_iterations_nearly_flat_and_fast_reduction():
    # dt = 1 makes the system conduction-dominated (k dt / (rho c h^2) up to 4e4): the hard case.
    iters, factors = {}, {}
    for n in (16, 32, 64):
        s = pan_blob(n, 1.0)
        hist = s.residual_history
        iters[n] = len(hist)
        factors[n] = hist[-1] ** (1 / len(hist))
    # measured: 11, 13, 15 iterations; mean reduction per iteration 0.12, 0.16, 0.21
    assert iters[64] <= 1.6 * iters[16], iters
    assert max(factors.values()) < 0.3, factors


def test_mg_pcg_well_conditioned_step():
    # the paper's regime (sec. 6.2): the rho c W1L6 identity term matters; measured 10, 12, 14 iterations
    # and mean reduction factors 0.09, 0.13, 0.18 per iteration for 16^3, 32^3, 64^3
    its = [len(pan_blob(n, 0.01).residual_history) for n in (16, 64)]
    assert its[1] <= 1.5 * its[0], its
    s = pan_blob(32, 0.01)
    assert s.residual_history[-1] ** (1 / len(s.residual_history)) < 0.2


def test_mg_pcg_step_is_bit_identical_on_one_and_two_threads():
    # 32^3: the red-black Gauss-Seidel colours and the node lists exceed the 1024 nodes below which a
    # pass runs on one thread, so two threads really split the sweeps, the matvecs and the dot products
    # (a resume with another --threads must not diverge: docs/heat.md, "Solver").
    previous = set_threads(None)
    try:
        runs = []
        for threads in (1, 2):
            set_threads(threads)
            s = pan_blob(32, 1.0)
            s.step(1.0)
            runs.append((s.T.copy(), s.T_rate.copy(), s.q.copy(), list(s.residual_history)))
    finally:
        set_threads(previous)
    for one, two in zip(*runs):
        np.testing.assert_array_equal(one, two)


def nearly_empty_shell(seed, tiny):
    """An MPM-like drop: ~200 active nodes, no fixed node, mass-dominated step (rho c W1L6 / b ~ 1e6
    against k / h^2 ~ 1e3), whose surface shell has rho c and fill down to `tiny` of a full node (nodes
    reached only by near-zero B-spline weights: the MPM's print_drop scene had 1e-32)."""
    rng = np.random.default_rng(seed)
    n = 12
    s = HeatSolver((n, n, n), 0.0125, params=gs4.first_order(0.5), tol=1e-10, max_iter=200)
    g = np.arange(n) - 5.3
    X, Y, Z = np.meshgrid(g, g, g, indexing="ij")
    r = np.sqrt(X**2 + Y**2 + 1.5 * Z**2)
    s.active[...] = r < 4.0
    shell = s.active & (r >= 2.5)
    scale = np.where(shell, tiny ** rng.uniform(0.3, 1.0, X.shape), 1.0)
    s.set_material(rho_c=500.0 * scale, k=0.2, ft=1.0, tau=0.0, fill=0.5 * scale)
    s.T[...] = np.where(s.active, 200 + rng.normal(size=X.shape), 0.0)
    s.init_rates()
    return s


@pytest.mark.parametrize("tiny", [1e-6, 1e-12, 1e-30])
def test_mg_pcg_nearly_empty_nodes_converge_in_few_iterations(tiny):
    # Before the lumped-Galerkin coarse capacity (coarse diag0 = mean of the 8 children) a coarse node
    # over nearly empty children divided the residual restricted from its full neighbours by a near-zero
    # diagonal: 8-12 iterations at 1e-6, 33-54 at 1e-12, no convergence in 2000 at 1e-30. Now 4.
    for seed in range(3):
        s = nearly_empty_shell(seed, tiny)
        info = s.step(3.6e-4)
        assert info.iterations <= 6, (seed, info.iterations)
        assert s.residual_history[-1] <= 1e-10


def test_non_convergence_is_reported():
    s = pan_blob(16, 1.0)
    s.max_iter = 2
    with pytest.raises(SimulationError, match="after 2 iterations"):
        s.step(1.0)


# ---- Fourier limit (F_T = 1): 1D slab against the analytic solution ----------------------------


def fourier_slab(n, dt, steps, params):
    """Slab 0 <= x <= 1 held at T = 0 at both ends, two sine modes initially, D = k/(rho c) = 0.5."""
    s = HeatSolver((n, 1, 1), 1.0 / (n - 1), params=params, tol=1e-13)
    x = np.linspace(0, 1, n)
    s.T[:, 0, 0] = np.sin(np.pi * x) + 0.5 * np.sin(3 * np.pi * x)
    s.fixed[[0, -1]] = 1
    s.set_material(rho_c=2.0, k=1.0, ft=1.0, tau=0.3)  # tau is irrelevant when F_T = 1
    s.init_rates()
    for _ in range(steps):
        s.step(dt)
    return x, s.T[:, 0, 0].copy()


def slab_exact(x, t, h=None):
    """Analytic (h=None) or semi-discrete (exact in time on the grid of spacing h) solution."""
    out = 0
    for m, amp in ((1, 1.0), (3, 0.5)):
        lam = (m * np.pi) ** 2 if h is None else 4 / h**2 * np.sin(m * np.pi * h / 2) ** 2
        out = out + amp * np.exp(-0.5 * lam * t) * np.sin(m * np.pi * x)
    return out


def test_fourier_slab_matches_analytic_solution():
    for n, tol in ((33, 2e-3), (65, 5e-4)):  # spatial error O(h^2)
        x, T = fourier_slab(n, 0.0025, 80, gs4.first_order(0.5))
        assert np.abs(T - slab_exact(x, 0.2)).max() < tol


@pytest.mark.parametrize("rho", [(0.5, 0.5), (0.8, 0.3), (1.0, 1.0), (0.0, 0.0)])
def test_fourier_slab_second_order_in_time(rho):
    n, t_end = 33, 0.2
    dts = np.array([t_end / 10, t_end / 20, t_end / 40])
    errs = []
    for dt in dts:
        x, T = fourier_slab(n, dt, round(t_end / dt), gs4.first_order(*rho))
        errs.append(np.abs(T - slab_exact(x, t_end, h=1 / (n - 1))).max())
    assert measured_order(errs, dts) >= 1.9, errs


def test_fourier_slab_backward_euler_is_first_order():
    n, t_end = 33, 0.2
    dts = np.array([t_end / 10, t_end / 20, t_end / 40])
    errs = []
    for dt in dts:
        x, T = fourier_slab(n, dt, round(t_end / dt), gs4.backward_euler_first())
        errs.append(np.abs(T - slab_exact(x, t_end, h=1 / (n - 1))).max())
    assert 0.9 <= measured_order(errs, dts) <= 1.1, errs


# ---- Cattaneo (F_T = 0) and C-F: a single mode and its characteristic equation -----------------

N_MODE, TAU, D = 32, 0.2, 1.0
K2 = 4 * N_MODE**2 * np.sin(np.pi / (2 * N_MODE)) ** 2  # discrete Neumann Laplacian eigenvalue, mode 1


def cf_roots(ft):
    """Roots of s^2 + (1/tau + D F_T K^2) s + D K^2 / tau = 0."""
    return np.roots([1.0, 1 / TAU + D * ft * K2, D * K2 / TAU])


def cf_mode(ft, dt, steps, params=None):
    """Insulated slab of N cells (nodes at cell centres); T = cos(pi x) with q_NL = 0 initially."""
    s = HeatSolver((N_MODE, 1, 1), 1.0 / N_MODE, params=params, tol=1e-13)
    x = (np.arange(N_MODE) + 0.5) / N_MODE
    mode = np.cos(np.pi * x)
    s.T[:, 0, 0] = mode
    s.set_material(rho_c=1.0, k=D, ft=ft, tau=TAU)
    s.init_rates()
    amp = [1.0]
    for _ in range(steps):
        s.step(dt)
        amp.append(s.T[:, 0, 0] @ mode / (mode @ mode))
    return np.array(amp), s


def exact_amplitude(ft, t):
    """T(t) of the mode with T(0) = 1, T'(0) = -D F_T K^2 (q_NL(0) = 0)."""
    s1, s2 = cf_roots(ft)
    c2 = (-D * ft * K2 - s1) / (s2 - s1)
    return np.real((1 - c2) * np.exp(s1 * t) + c2 * np.exp(s2 * t))


def prony_roots(amp, dt):
    """Continuous roots of the two-term recurrence that best fits the sampled amplitude."""
    M = np.column_stack([amp[1:-1], amp[:-2]])
    c1, c0 = np.linalg.lstsq(M, amp[2:], rcond=None)[0]
    return np.log(np.roots([1.0, -c1, -c0]).astype(complex)) / dt


@pytest.mark.parametrize("ft", [0.0, 0.3])
def test_cf_mode_decay_and_frequency_match_characteristic_equation(ft):
    s_exact = cf_roots(ft)[np.argmax(cf_roots(ft).imag)]
    assert s_exact.imag > 0  # underdamped: a damped heat wave
    t_end, errs, dts = 1.0, [], np.array([1 / 40, 1 / 80, 1 / 160])
    for dt in dts:
        amp, _ = cf_mode(ft, dt, round(t_end / dt))
        s_num = prony_roots(amp[10:], dt)  # past the spurious roots' transient (|z| ~ 0.2 per step)
        s_num = s_num[np.argmax(s_num.imag)]
        errs.append(abs(s_num - s_exact) / abs(s_exact))
        traj = np.abs(amp - exact_amplitude(ft, dt * np.arange(len(amp)))).max()
        assert traj < 20 * dt**2
    # decay rate -Re s and frequency Im s: measured relative error 2.1e-4 at dt = 1/160, order 2.00
    assert errs[-1] < 5e-4, errs
    assert measured_order(errs, dts) >= 1.9, errs


def test_cf_mode_roots_match_continuous_heat_wave():
    # with the continuous k = pi the same roots within the O(h^2) spatial error
    s = cf_roots(0.0)
    s_cont = np.roots([1.0, 1 / TAU, D * np.pi**2 / TAU])
    assert np.abs(np.sort_complex(s) - np.sort_complex(s_cont)).max() / np.abs(s_cont).max() < 1e-3


# ---- conservation ------------------------------------------------------------------------------


def test_total_heat_conserved_with_insulated_walls():
    s = random_blob((12, 10, 9), seed=3)
    s.source[...] = 0
    s.init_rates()
    s.tol = 1e-6  # loose on purpose: the flux-form rate update conserves whatever the tolerance
    h0 = s.total_heat()
    for _ in range(20):
        s.step(0.05)
    assert abs(s.total_heat() - h0) < 1e-12 * np.abs(s.rho_c * s.T).sum() * s.h**3
    assert np.abs(s.T).max() < 10  # and it did evolve something
    assert np.abs(s.T - random_blob((12, 10, 9), seed=3).T).max() > 1e-2


# ---- input errors ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "field,value,match", [("k", -1.0, "k must"), ("tau", -0.1, "tau must"), ("ft", 1.5, "ft must"), ("rho_c", 0.0, "rho_c"),
                        ("fill", 0.0, "fill must")]
)
def test_bad_material_is_rejected(field, value, match):
    s = HeatSolver((4, 4, 4), 0.1)
    with pytest.raises(InputError, match=match):
        s.set_material(**{field: value})


def test_bad_values_written_into_views_are_rejected_at_step():
    s = HeatSolver((4, 4, 4), 0.1)
    s.tau[1, 2, 3] = -1.0
    with pytest.raises(InputError, match="tau must be >= 0"):
        s.step(0.1)
    s.tau[1, 2, 3] = 0.0
    s.ft[0, 0, 0] = 2.0
    with pytest.raises(InputError, match="F_T must lie in"):
        s.step(0.1)


@pytest.mark.parametrize("dt", [0.0, -1.0])
def test_bad_dt_is_rejected(dt):
    with pytest.raises(InputError, match="dt must be > 0"):
        HeatSolver((4, 4, 4), 0.1).step(dt)


def test_explicit_params_are_rejected():
    with pytest.raises(InputError, match="params"):
        HeatSolver((4, 4, 4), 0.1, params=gs4.forward_euler_first())
