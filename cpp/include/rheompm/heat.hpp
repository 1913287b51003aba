// GS4-I semi-implicit step of C-F (Cattaneo-Fourier) heat transfer, per node and per face.
// Derivation and the deviations from the paper's eqs. (39)-(41), (47)-(53): docs/derivations.md,
// "Non-Fourier (C-F) heat transfer".
//
// Equations (q = q_L + q_NL, q_L = -k F_T grad T):
//   rho c T' = -div(q_L + q_NL) + S,     tau q_NL' + q_NL = -k (1 - F_T) grad T
// enforced at the GS4 algorithmic state (rates at +W1L6, values at +W1L4 and W2L5 dt of the increments).
// With b = W2L5 dt and a = tau W1L6 + b the q_NL equation gives, for the temperature prediction T~,
//   dq'  = -(k (1 - F_T) grad T~ + q^p + tau q'_n) / a,                 q^p = q_n + W1L4 dt q'_n
//   q~   = -k (1 - F_T) (b/a) grad T~ + q*,   q* = tau (W1L6 q^p - b q'_n) / a
// and the temperature equation becomes one elliptic solve for the rate increment dT':
//   rho c W1L6 dT' - b div(k_eff grad dT') = -rho c T'_n + div(k_eff grad T^p) - div q* + S,
//   k_eff = k (F_T + (1 - F_T) b/a),   T^p = T_n + W1L4 dt T'_n,   T~ = T^p + b dT'.
#pragma once
#include "rheompm/gs4.hpp"

namespace rheompm {

// Step constants shared by every node and face of one step.
struct HeatStepCoeffs {
  Real rate;     // W1L6: weight of the rate increment in the algorithmic rate
  Real b;        // W2L5 dt: weight of the rate increment in the algorithmic value
  Real predict;  // W1L4 dt: weight of the old rate in the prediction
  Real l4dt, l5dt;
};

RHEOMPM_HD HeatStepCoeffs heat_step_coeffs(const Gs4First& p, Real dt) {
  return {p.W1L6, p.W2L5 * dt, p.W1L4 * dt, p.l4 * dt, p.l5 * dt};
}

// a = tau W1L6 + W2L5 dt: the q_NL equation's coefficient of its rate increment. Positive whenever
// tau >= 0, dt > 0 and the GS4 parameters are implicit (W2L5 > 0).
RHEOMPM_HD Real heat_q_denominator(const HeatStepCoeffs& c, Real tau) { return tau * c.rate + c.b; }

// Conductivity seen by the implicit solve: the local part plus the share of the non-local flux that
// responds within the step (b/a -> 1 as tau -> 0, the Fourier limit; -> 0 as tau -> infinity).
RHEOMPM_HD Real heat_effective_conductivity(const HeatStepCoeffs& c, Real k, Real ft, Real tau) {
  return k * (ft + (1 - ft) * c.b / heat_q_denominator(c, tau));
}

// The part of q~_NL fixed by the old state (one flux component).
RHEOMPM_HD Real heat_q_history(const HeatStepCoeffs& c, Real tau, Real q_pred, Real q_rate) {
  return tau * (c.rate * q_pred - c.b * q_rate) / heat_q_denominator(c, tau);
}

// Rate increment of q_NL (one component) from the flux -k (1 - F_T) grad T~ at the solved prediction.
RHEOMPM_HD Real heat_q_rate_increment(const HeatStepCoeffs& c, Real tau, Real nonlocal_flux, Real q_pred,
                                      Real q_rate) {
  return (nonlocal_flux - q_pred - tau * q_rate) / heat_q_denominator(c, tau);
}

// The GS4 prediction u^p = u_n + W1L4 dt u'_n and the update u_{n+1}, u'_{n+1} (gs4.hpp's formulas
// with the step's dt folded in).
RHEOMPM_HD Real heat_predict(const HeatStepCoeffs& c, Real u, Real u_rate) { return u + c.predict * u_rate; }
RHEOMPM_HD void heat_update(const HeatStepCoeffs& c, Real& u, Real& u_rate, Real d_rate) {
  u += c.l4dt * u_rate + c.l5dt * d_rate;
  u_rate += d_rate;
}

}  // namespace rheompm
