// The virtual rheometer: one homogeneous material point under a constant velocity gradient.
#pragma once
#include <stdexcept>
#include <string>
#include <vector>

#include "rheompm/gs4.hpp"
#include "rheompm/viscosity.hpp"

namespace rheompm {

// Raised when a step cannot be completed; the message names the time and the cause.
struct RheometerError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// Rows (t, sxx, syy, szz, sxy, sxz, syz) of the total viscous stress from sigma_NL = 0 at t = 0 up to
// t_end exactly (the last step is shortened when t_end / dt is not whole).
std::vector<double> rheometer_startup(const ViscosityParams& p, const Gs4First& g, const Mat3& L, double t_end,
                                      double dt, bool implicit);

struct SteadyState {
  Sym3 stress;      // total viscous stress
  double t;         // time reached
  double residual;  // |d sigma_NL/dt| lambda_ref / |sigma_NL| at the end
  bool converged;
};

// Integrates (implicit GS4-I, growing steps) until the relative change of sigma_NL per lambda_ref
// falls below tol, or t_max is reached.
SteadyState rheometer_steady(const ViscosityParams& p, const Gs4First& g, const Mat3& L, double lambda_ref,
                             double tol, double t_max);

struct Oscillation {
  double g_storage, g_loss;  // first harmonic of sigma_xy / gamma0: in phase with the strain, with the rate
  int cycles;                // cycles integrated
  double change;             // estimated relative change of (G', G'') still to come
  bool periodic;             // change < tol
};

// Oscillatory shear gamma = gamma0 sin(omega t) from rest (L_xy = gamma0 omega cos(omega t), evaluated at
// the GS4-I weighted time t_n + W1 dt of each step), steps_per_cycle implicit steps per cycle, cycle by
// cycle until the first harmonic's estimated remaining relative change is below tol, or max_cycles.
Oscillation rheometer_oscillatory(const ViscosityParams& p, const Gs4First& g, double gamma0, double omega,
                                  int steps_per_cycle, double tol, int max_cycles);

}  // namespace rheompm
