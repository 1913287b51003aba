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

// The density carried by a map with displacement gradient G (explicit GS4 step: docs/derivations.md,
// "Continuity along the grid's motion"): ln(rho_new / rho) = -tr G + c2 tr(G G), second order in G.
// Predicted state x~ (G = grad u~ at x~, so dx_n/dx~ = I - G): c2 = -1/2. Step x_n -> x_n+1 with the grid
// at x~ = x_n + W1 u: c2 = (1 - 2 W1) / 2. Linear in G, the density is then integrated with the motion by
// the GS4-II formulas themselves, which keeps the designed step limit for every mode of the grid and for a
// particle's affine mode; the GS4-I continuity below gives an unstable pair (amplification > 1 at any step).
RHEOMPM_HD Real density_after_displacement(Real rho, const Mat3& G, Real c2) {
  Real tr_GG = 0;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) tr_GG += G(r, c) * G(c, r);
  return rho * std::exp(-(G(0, 0) + G(1, 1) + G(2, 2)) + c2 * tr_GG);
}

// Explicit GS4-I step of D(rho)/Dt = -rho div(v) along the particle path (the semi-implicit schemes).
RHEOMPM_HD void continuity_update(const Gs4First& p, Real& rho, Real& rho_rate, Real div_v, Real dt) {
  const Real rho_pred = gs4_predict(p, rho, rho_rate, dt);
  const Real d = gs4_rate_increment(p, -rho_pred * div_v, rho_rate);
  gs4_update(p, rho, rho_rate, d, dt);
}

}  // namespace rheompm
