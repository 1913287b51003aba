// Weakly compressible equation of state (Tait, paper eq. 27) and the GS4-I continuity update
// of the density (paper Appendix D, rederived in docs/derivations.md).
#pragma once
#include <cmath>

#include "rheompm/gs4.hpp"
#include "rheompm/mat3.hpp"

namespace rheompm {

struct EosParams {
  Real rho0;   // reference density [kg/m^3]
  Real c0;     // speed of sound at rest [m/s]
  Real gamma;  // Tait exponent (7 for water-like liquids)
};

// x^y, by repeated squaring when y is a small whole number (gamma = 7 is the usual case): pow() was
// a tenth of the step's time.
RHEOMPM_HD Real power(Real x, Real y) {
  const int n = static_cast<int>(y);
  if (Real(n) != y || n < 0 || n > 16) return std::pow(x, y);
  Real result = 1, base = x;
  for (int k = n; k > 0; k >>= 1) {
    if (k & 1) result *= base;
    base *= base;
  }
  return result;
}

RHEOMPM_HD Real tait_pressure(const EosParams& e, Real rho) {
  return e.rho0 * e.c0 * e.c0 / e.gamma * (power(rho / e.rho0, e.gamma) - 1);
}

// Local sound speed dp/drho^(1/2) = c0 (rho/rho0)^((gamma-1)/2): the acoustic time-step limit uses it.
RHEOMPM_HD Real tait_sound_speed(const EosParams& e, Real rho) {
  return e.c0 * power(rho / e.rho0, Real(0.5) * (e.gamma - 1));
}

// The density at the predicted positions x~ of the explicit GS4 step, carried there by the grid's motion
// (docs/derivations.md, "Continuity with the motion"): G = grad u~ at x~ of the displacement to x~, so
// dx_n/dx~ = I - G and rho~ = rho_n det(I - G), taken as rho_n exp(-tr G - tr(G G)/2) (equal to O(G^3),
// and positive for any G).
RHEOMPM_HD Real density_at_prediction(Real rho, const Mat3& G) {
  Real tr_GG = 0;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) tr_GG += G(r, c) * G(c, r);
  return rho * std::exp(-(G(0, 0) + G(1, 1) + G(2, 2)) - Real(0.5) * tr_GG);
}

// Explicit GS4-I step of D(rho)/Dt = -rho div(v) along the particle path.
RHEOMPM_HD void continuity_update(const Gs4First& p, Real& rho, Real& rho_rate, Real div_v, Real dt) {
  const Real rho_pred = gs4_predict(p, rho, rho_rate, dt);
  const Real d = gs4_rate_increment(p, -rho_pred * div_v, rho_rate);
  gs4_update(p, rho, rho_rate, d, dt);
}

// The free-surface pressure of paper sec. 5.4: the zero normal traction n . (-p I + sigma_v) . n = 0
// (eq. 28) for a unit normal n gives p = n . sigma_v . n = sum_ij sigma_v,ij n_i n_j, i.e.
// s_xx nx^2 + s_yy ny^2 + s_zz nz^2 + 2 (s_xy nx ny + s_xz nx nz + s_yz ny nz). The printed eq. (29)
// counts each s_ii n_i^2 twice (docs/derivations.md, "Partitioned GS4"). n need not be normalized.
RHEOMPM_HD Real normal_stress_pressure(const Sym3& sigma_v, const Real n[3]) {
  const Real nn = n[0] * n[0] + n[1] * n[1] + n[2] * n[2];
  if (!(nn > 0)) return 0;
  const Real q = sigma_v.s[0] * n[0] * n[0] + sigma_v.s[1] * n[1] * n[1] + sigma_v.s[2] * n[2] * n[2] +
                 2 * (sigma_v.s[3] * n[0] * n[1] + sigma_v.s[4] * n[0] * n[2] + sigma_v.s[5] * n[1] * n[2]);
  return q / nn;
}

}  // namespace rheompm
