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
      std::snprintf(buf, sizeof buf, "backbone stretch Lambda^2 = %.6g <= 0 at t = %.9g", xpp_stretch_squared(p, s), t);
      break;
    case kStepNonFinite:
      std::snprintf(buf, sizeof buf, "non-finite stress at t = %.9g", t);
      break;
    default:
      std::snprintf(buf, sizeof buf, "Newton iterations of the implicit GS4-I step did not converge at t = %.9g", t);
  }
  return buf;
}

void push_total(std::vector<double>& out, double t, const ViscosityParams& p, const Sym3& D, const Sym3& s) {
  const Sym3 total = local_viscous_stress(p, D) + s;
  out.push_back(t);
  out.insert(out.end(), total.s, total.s + 6);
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
    const int st = implicit ? implicit_stress_step(g, p, s, sdot, L, t1 - t0) : explicit_stress_step(g, p, s, sdot, L, t1 - t0);
    if (st != kStepOk || !all_finite(s)) throw RheometerError(failure(st ? st : kStepNonFinite, t0, p, s));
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
    Sym3 s1 = s, sdot1 = sdot;
    const int st = implicit_stress_step(g, p, s1, sdot1, L, dt);
    if (st == kStepNewtonFailed && dt > 1e-12 * lambda_ref) {
      dt *= 0.25;
      continue;
    }
    if (st != kStepOk) throw RheometerError(failure(st, t, p, s));
    s = s1;
    sdot = sdot1;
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

}  // namespace rheompm
