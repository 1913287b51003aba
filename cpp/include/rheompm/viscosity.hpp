// The unified viscosity model (paper sec. 4.3-4.5): sigma_v = sigma_L + sigma_NL with
//   sigma_L = 2 Fv mu D,
//   sigma_NL^ + (1/lambda_b) [ (alpha/G0) s.s + f s + G0 (f - 1) I ] = 2 G0 D      (XPP, Verbeeten 2001)
// where s^ = Ds/Dt - L.s - s.L^T is the upper-convected derivative and G0 = (1 - Fv) mu / lambda_b.
// f = 1, alpha = 0 gives Oldroyd-B (0 < Fv < 1) and UCM (Fv = 0); Fv = 1 is Newtonian.
// Derivation and the comparison with the paper's eqs. (10)-(11): docs/derivations.md, "XPP".
#pragma once
#include <cmath>

#include "rheompm/mat3.hpp"

namespace rheompm {

enum ViscosityModel : int { kNewtonian = 0, kOldroydB = 1, kUCM = 2, kXPP = 3 };

struct ViscosityParams {
  int model;       // ViscosityModel
  Real mu;         // total zero-shear viscosity [Pa s]
  Real fv;         // local fraction Fv in [0, 1]
  Real lambda_b;   // backbone orientation relaxation time [s]
  Real lambda_0s;  // backbone stretch relaxation time at equilibrium [s]
  Real alpha;      // anisotropy
  Real q;          // number of arms; nu = 2 / q
  Real g0;         // plateau modulus [Pa]
};

enum StressStatus : int { kStressOk = 0, kStretchNonPositive = 1, kStressNonFinite = 2 };

RHEOMPM_HD bool has_nonlocal_stress(const ViscosityParams& p) { return p.model != kNewtonian && p.fv < 1; }

RHEOMPM_HD Sym3 local_viscous_stress(const ViscosityParams& p, const Sym3& D) {
  return (2 * p.fv * p.mu) * D;
}

// Backbone stretch squared, Lambda^2 = 1 + tr(s) / (3 G0).
RHEOMPM_HD Real xpp_stretch_squared(const ViscosityParams& p, const Sym3& s) { return 1 + trace(s) / (3 * p.g0); }

// Material rate D(sigma_NL)/Dt at stress s and velocity gradient L (L_ij = du_i/dx_j).
// Returns a StressStatus; `rate` is written only when the status is kStressOk.
RHEOMPM_HD int nonlocal_stress_rate(const ViscosityParams& p, const Sym3& s, const Mat3& L, Sym3& rate) {
  if (!has_nonlocal_stress(p)) {
    rate = zero_sym();
    return kStressOk;
  }
  const Sym3 D = sym_part(L);
  Real f = 1, alpha = 0;
  if (p.model == kXPP) {
    const Real stretch2 = xpp_stretch_squared(p, s);
    if (!(stretch2 > 0)) return kStretchNonPositive;
    const Real stretch = std::sqrt(stretch2);
    const Real lambda_s = p.lambda_0s * std::exp(-(2 / p.q) * (stretch - 1));
    alpha = p.alpha;
    f = 2 * (p.lambda_b / lambda_s) * (1 - 1 / stretch) +
        (1 - alpha * ddot(s, s) / (3 * p.g0 * p.g0)) / stretch2;
  }
  const Real inv_lb = 1 / p.lambda_b;
  Sym3 r = convect(L, s) + (2 * p.g0) * D - (inv_lb * f) * s;
  if (alpha != 0) r = r - (inv_lb * alpha / p.g0) * square(s);
  const Real iso = inv_lb * p.g0 * (f - 1);
  r.s[0] -= iso;
  r.s[1] -= iso;
  r.s[2] -= iso;
  if (!all_finite(r)) return kStressNonFinite;
  rate = r;
  return kStressOk;
}

}  // namespace rheompm
