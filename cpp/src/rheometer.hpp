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

}  // namespace rheompm
