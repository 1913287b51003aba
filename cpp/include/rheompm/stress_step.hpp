// One GS4-I time step of the non-local viscous stress sigma_NL (value s, material rate s') for a
// velocity gradient L held fixed over the step. The MPM uses the explicit form, the rheometer the
// implicit one; both enforce s'~ = nonlocal_stress_rate(s~, L) with the GS4-I updates of gs4.hpp.
#pragma once
#include <cmath>

#include "rheompm/gs4.hpp"
#include "rheompm/viscosity.hpp"

namespace rheompm {

enum StepStatus : int {
  kStepOk = 0,
  kStepStretchNonPositive = 1,
  kStepNonFinite = 2,
  kStepNewtonFailed = 3,
  kStepConformationNotPositive = 4
};

RHEOMPM_HD Real max_abs(const Sym3& a) {
  Real m = 0;
  for (int k = 0; k < 6; ++k) m = std::fmax(m, std::fabs(a.s[k]));
  return m;
}

// The conformation tensor c = I + sigma_NL / G0 of a non-local model must stay positive definite
// (Sylvester's criterion); an implicit step may have spurious roots that violate it.
RHEOMPM_HD bool conformation_positive(const ViscosityParams& p, const Sym3& s) {
  if (!has_nonlocal_stress(p)) return true;
  const Sym3 c = identity_sym() + (1 / p.g0) * s;
  const Real xx = c.s[0], yy = c.s[1], zz = c.s[2], xy = c.s[3], xz = c.s[4], yz = c.s[5];
  const Real m2 = xx * yy - xy * xy;
  const Real m3 = xx * (yy * zz - yz * yz) - xy * (xy * zz - yz * xz) + xz * (xy * yz - yy * xz);
  return xx > 0 && m2 > 0 && m3 > 0;
}

// Explicit GS4-I: the rate is evaluated at the prediction s~ = s_n + W1L4 dt s'_n.
RHEOMPM_HD int explicit_stress_step(const Gs4First& g, const ViscosityParams& p, Sym3& s, Sym3& sdot,
                                    const Mat3& L, Real dt) {
  Sym3 rate;
  const int st = nonlocal_stress_rate(p, gs4_predict(g, s, sdot, dt), L, rate);
  if (st != kStressOk) return st;
  gs4_update(g, s, sdot, gs4_rate_increment(g, rate, sdot), dt);
  return kStepOk;
}

// Implicit GS4-I: Newton on the 6 rate increments d of
//   r(d) = s'_n + W1L6 d - rate(s_n + W1L4 dt s'_n + W2L5 dt d) = 0,
// with a finite-difference Jacobian (its error only slows convergence, the converged d is exact)
// and step halving when a trial state leaves the model's domain (Lambda^2 <= 0 or c not positive definite).
// s and s' are changed only on success.
RHEOMPM_HD int implicit_stress_step(const Gs4First& g, const ViscosityParams& p, Sym3& s, Sym3& sdot,
                                    const Mat3& L, Real dt, int max_iter = 40) {
  if (!has_nonlocal_stress(p)) return explicit_stress_step(g, p, s, sdot, L, dt);
  const Sym3 pred = gs4_predict(g, s, sdot, dt);
  const Real c = g.W2L5 * dt;
  auto residual = [&](const Sym3& d, Sym3& r, Sym3& rate) {
    const Sym3 trial = pred + c * d;
    const int st = nonlocal_stress_rate(p, trial, L, rate);
    if (st != kStressOk) return st;
    if (!conformation_positive(p, trial)) return int(kStepConformationNotPositive);
    r = sdot + g.W1L6 * d - rate;
    return int(kStressOk);
  };
  Sym3 d = zero_sym(), r, rate;
  if (int st = residual(d, r, rate)) return st;
  const Sym3 guess = gs4_rate_increment(g, rate, sdot);  // the explicit step
  Sym3 r_guess, rate_guess;
  if (residual(guess, r_guess, rate_guess) == kStressOk) {
    d = guess;
    r = r_guess;
    rate = rate_guess;
  }
  // Rate scale for the stopping test; its floor covers the round-off of the relaxation terms
  // (G0 (f - 1) / lambda with f close to 1), which does not vanish as the flow rate goes to zero.
  const Real inv_time = p.model == kXPP ? std::fmax(1 / p.lambda_b, 1 / p.lambda_0s) : 1 / p.lambda_b;
  const Real rate_scale = std::fmax(std::fmax(max_abs(sdot), 2 * p.g0 * max_abs(sym_part(L))),
                                    Real(1e-2) * (p.g0 + max_abs(pred)) * inv_time);
  for (int it = 0; it < max_iter; ++it) {
    // J = W1L6 I - c d(rate)/ds, by forward differences on the stress.
    const Sym3 st = pred + c * d;
    const Real h = Real(1e-7) * std::fmax(max_abs(st), p.g0);
    Real J[6][6];
    for (int k = 0; k < 6; ++k) {
      Sym3 sp = st, rp;
      sp.s[k] += h;
      if (nonlocal_stress_rate(p, sp, L, rp) != kStressOk) return kStepNewtonFailed;
      for (int i = 0; i < 6; ++i) J[i][k] = (i == k ? g.W1L6 : Real(0)) - c * (rp.s[i] - rate.s[i]) / h;
    }
    // Solve J step = r by Gaussian elimination with partial pivoting.
    Real b[6];
    for (int i = 0; i < 6; ++i) b[i] = r.s[i];
    for (int col = 0; col < 6; ++col) {
      int piv = col;
      for (int i = col + 1; i < 6; ++i)
        if (std::fabs(J[i][col]) > std::fabs(J[piv][col])) piv = i;
      if (!(std::fabs(J[piv][col]) > 0)) return kStepNewtonFailed;
      for (int k = 0; k < 6; ++k) {
        const Real t = J[col][k];
        J[col][k] = J[piv][k];
        J[piv][k] = t;
      }
      const Real tb = b[col];
      b[col] = b[piv];
      b[piv] = tb;
      for (int i = col + 1; i < 6; ++i) {
        const Real f = J[i][col] / J[col][col];
        for (int k = col; k < 6; ++k) J[i][k] -= f * J[col][k];
        b[i] -= f * b[col];
      }
    }
    Sym3 step;
    for (int i = 5; i >= 0; --i) {
      Real v = b[i];
      for (int k = i + 1; k < 6; ++k) v -= J[i][k] * step.s[k];
      step.s[i] = v / J[i][i];
    }
    Real lam = 1;
    Sym3 dn = d - step;
    while (residual(dn, r, rate) != kStressOk) {
      lam *= Real(0.5);
      if (lam < Real(1e-6)) return kStepNewtonFailed;
      dn = d - lam * step;
    }
    d = dn;
    const Real scale = std::fmax(std::fmax(rate_scale, max_abs(d)), max_abs(rate));
    if (lam == 1 && max_abs(step) <= Real(1e-12) * scale) {
      Sym3 s1 = s, sdot1 = sdot;
      gs4_update(g, s1, sdot1, d, dt);
      if (!all_finite(s1)) return kStepNonFinite;
      if (!conformation_positive(p, s1)) return kStepConformationNotPositive;
      s = s1;
      sdot = sdot1;
      return kStepOk;
    }
  }
  return kStepNewtonFailed;
}

}  // namespace rheompm
