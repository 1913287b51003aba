// Integration loops of the virtual rheometer; the stress step itself is stress_step.hpp, shared with the MPM.
#include "rheometer.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "rheompm/stress_step.hpp"

namespace rheompm {

namespace {

std::string failure(int status, double t, const ViscosityParams& p, const Sym3& s) {
  char buf[256];
  switch (status) {
    case kStepStretchNonPositive:
      std::snprintf(buf, sizeof buf, "backbone stretch Lambda^2 = %.6g <= 0 in the step from t = %.9g", xpp_stretch_squared(p, s), t);
      break;
    case kStepConformationNotPositive:
      std::snprintf(buf, sizeof buf,
                    "the conformation tensor I + sigma_NL/G0 loses positive definiteness in the step from t = %.9g, "
                    "also with up to 65536 substeps: the model has no bounded solution here, or --dt is too large",
                    t);
      break;
    case kStepNonFinite:
      std::snprintf(buf, sizeof buf, "non-finite stress in the step from t = %.9g", t);
      break;
    default:
      std::snprintf(buf, sizeof buf, "Newton iterations of the implicit GS4-I step from t = %.9g did not converge, also with up to 65536 substeps", t);
  }
  return buf;
}

void push_total(std::vector<double>& out, double t, const ViscosityParams& p, const Sym3& D, const Sym3& s) {
  const Sym3 total = local_viscous_stress(p, D) + s;
  out.push_back(t);
  out.insert(out.end(), total.s, total.s + 6);
}

// One implicit step; where Newton fails or finds a root outside the model's domain, the step is
// retried as two half steps (up to 2^16 substeps), so large steps stay usable where the solution is smooth.
int implicit_step_split(const ViscosityParams& p, const Gs4First& g, Sym3& s, Sym3& sdot, const Mat3& L, double dt,
                        int depth = 0) {
  const int st = implicit_stress_step(g, p, s, sdot, L, dt);
  if (st == kStepOk || depth == 16) return st;
  if (st != kStepNewtonFailed && st != kStepConformationNotPositive) return st;
  if (int st1 = implicit_step_split(p, g, s, sdot, L, dt / 2, depth + 1)) return st1;
  return implicit_step_split(p, g, s, sdot, L, dt / 2, depth + 1);
}

}  // namespace

std::vector<double> rheometer_startup(const ViscosityParams& p, const Gs4First& g, const Mat3& L, double t_end,
                                      double dt, bool implicit) {
  const Sym3 D = sym_part(L);
  Sym3 s = zero_sym(), sdot;
  if (int st = nonlocal_stress_rate(p, s, L, sdot)) throw RheometerError(failure(st, 0, p, s));
  const long n = std::max(1L, static_cast<long>(std::ceil(t_end / dt * (1 - 1e-12))));
  std::vector<double> out;
  out.reserve(7 * (n + 1));
  push_total(out, 0, p, D, s);
  for (long k = 0; k < n; ++k) {
    const double t0 = k * dt, t1 = k + 1 == n ? t_end : (k + 1) * dt;
    const int st = implicit ? implicit_step_split(p, g, s, sdot, L, t1 - t0) : explicit_stress_step(g, p, s, sdot, L, t1 - t0);
    if (st != kStepOk) throw RheometerError(failure(st, t0, p, s));
    if (!all_finite(s)) throw RheometerError(failure(kStepNonFinite, t0, p, s));
    if (!conformation_positive(p, s)) throw RheometerError(failure(kStepConformationNotPositive, t0, p, s));
    push_total(out, t1, p, D, s);
  }
  return out;
}

SteadyState rheometer_steady(const ViscosityParams& p, const Gs4First& g, const Mat3& L, double lambda_ref,
                             double tol, double t_max) {
  const Sym3 D = sym_part(L);
  Sym3 s = zero_sym(), sdot;
  if (!has_nonlocal_stress(p)) return {local_viscous_stress(p, D), 0, 0, true};
  if (int st = nonlocal_stress_rate(p, s, L, sdot)) throw RheometerError(failure(st, 0, p, s));
  // Resolve the start-up transient (time scales lambda_ref and 1/|L|), then let the step grow:
  // the steady state of the implicit scheme is the exact one, whatever the step.
  const double rate = max_abs(D);
  double dt = 0.05 * std::min(lambda_ref, rate > 0 ? 1 / rate : lambda_ref), t = 0, res = INFINITY;
  int quiet_steps = 0;  // consecutive steps below tol, so a stress overshoot's turning point is not taken as steady
  while (t < t_max) {
    const int st = implicit_step_split(p, g, s, sdot, L, dt);
    if (st != kStepOk) throw RheometerError(failure(st, t, p, s));
    t += dt;
    Sym3 r;
    if (int st2 = nonlocal_stress_rate(p, s, L, r)) throw RheometerError(failure(st2, t, p, s));
    const double size = max_abs(s);
    res = size > 0 ? max_abs(r) * lambda_ref / size : 0;
    quiet_steps = res < tol ? quiet_steps + 1 : 0;
    if (quiet_steps >= 5) return {local_viscous_stress(p, D) + s, t, res, true};
    dt = std::min(1.1 * dt, 10 * lambda_ref);
  }
  return {local_viscous_stress(p, D) + s, t, res, false};
}

Oscillation rheometer_oscillatory(const ViscosityParams& p, const Gs4First& g, double gamma0, double omega,
                                  int steps_per_cycle, double tol, int max_cycles) {
  const double period = 2 * M_PI / omega, dt = period / steps_per_cycle;
  auto shear = [&](double t) {
    Mat3 L = zero3();
    L(0, 1) = gamma0 * omega * std::cos(omega * t);
    return L;
  };
  Sym3 s = zero_sym(), sdot;
  if (int st = nonlocal_stress_rate(p, s, shear(0), sdot)) throw RheometerError(failure(st, 0, p, s));
  const bool nonlocal = has_nonlocal_stress(p);
  double gp = 0, gpp = 0, change = INFINITY;
  int cycle = 0;
  while (cycle < max_cycles && !(change < tol)) {
    // The integrand sigma_xy(t) sin/cos(omega t) is periodic: the rectangle rule over one cycle is exact
    // for the first harmonic of the sampled values.
    double a = 0, b = 0;
    for (int k = 0; k < steps_per_cycle; ++k) {
      const double t0 = (double(cycle) * steps_per_cycle + k) * dt;
      if (nonlocal) {
        const int st = implicit_step_split(p, g, s, sdot, shear(t0 + g.W1 * dt), dt);
        if (st != kStepOk) throw RheometerError(failure(st, t0, p, s));
      }
      const double t1 = t0 + dt;
      const double sxy = s.s[3] + local_viscous_stress(p, sym_part(shear(t1))).s[3];
      a += sxy * std::sin(omega * t1);
      b += sxy * std::cos(omega * t1);
    }
    const double gp1 = 2 * a / (steps_per_cycle * gamma0), gpp1 = 2 * b / (steps_per_cycle * gamma0);
    // A transient decaying like exp(-t / lambda_b) leaves about (lambda_b / period) times the last
    // cycle's change still to come.
    const double size = std::hypot(gp1, gpp1), remaining = std::fmax(1.0, p.lambda_b / period);
    change = size > 0 ? remaining * std::hypot(gp1 - gp, gpp1 - gpp) / size : 0;
    gp = gp1;
    gpp = gpp1;
    ++cycle;
    if (!nonlocal) change = 0;  // the Newtonian stress has no memory: one cycle is periodic
  }
  return {gp, gpp, cycle, change, change < tol};
}

}  // namespace rheompm
