// GS4 algorithmic parameters (Tamma et al. 2000; Zhou & Tamma 2004) and the update formulas
// shared by every integrator in rheompm. Derivations: docs/derivations.md, "GS4".
//
// First-order systems (GS4-I), value u and rate u' with the equation u' = f(u) enforced at the
// algorithmic state:
//   u'~ = u'_n + W1L6 du',   u~ = u_n + W1L4 dt u'_n + W2L5 dt du'
//   u'_{n+1} = u'_n + du',   u_{n+1} = u_n + l4 dt u'_n + l5 dt du'
// Second-order systems (GS4-II), position x, velocity v, acceleration a with M a = F(x, v):
//   a~ = a_n + W1L6 da,  v~ = v_n + W1L4 dt a_n + W2L5 dt da,
//   x~ = x_n + W1L1 dt v_n + W2L2 dt^2 a_n + W3L3 dt^2 da
//   a_{n+1} = a_n + da,  v_{n+1} = v_n + l4 dt a_n + l5 dt da,
//   x_{n+1} = x_n + l1 dt v_n + l2 dt^2 a_n + l3 dt^2 da
// The explicit forms evaluate f or F at the prediction (da = 0 inside x~, v~) and solve the
// algorithmic equation for the increment alone.
#pragma once
#include "rheompm/real.hpp"

namespace rheompm {

struct Gs4First {
  Real W1, W1L4, W1L6, W2L5, l4, l5;
};

struct Gs4Second {
  Real W1, W1L1, W2L2, W3L3, W1L4, W2L5, W1L6, l1, l2, l3, l4, l5;
};

// GS4-I with principal root rho_inf and spurious root rho_inf_s at lambda dt -> infinity
// (paper eq. 46, which is correct for first-order systems).
RHEOMPM_HD Gs4First gs4_first(Real rho, Real rho_s) {
  Gs4First p;
  p.W1 = Real(1) / (1 + rho);
  p.W1L4 = p.W1;
  p.W1L6 = (3 + rho + rho_s - rho * rho_s) / (2 * (1 + rho) * (1 + rho_s));
  p.W2L5 = Real(1) / ((1 + rho) * (1 + rho_s));
  p.l4 = 1;
  p.l5 = Real(1) / (1 + rho_s);
  return p;
}

// Backward Euler written in the same variables: u'_{n+1} = f(u_{n+1}), u_{n+1} = u_n + dt u'_{n+1}.
RHEOMPM_HD Gs4First backward_euler_first() { return {1, 1, 1, 1, 1, 1}; }

// GS4-II designed for second-order systems: the principal pair of roots goes to -rho_inf and the
// spurious root to -rho_inf_s as omega dt -> infinity, second order for all 0 <= rho_s <= rho <= 1.
// For rho_s = rho it is Chung & Hulbert's generalized-alpha method. Derived in docs/derivations.md.
RHEOMPM_HD Gs4Second gs4_second(Real rho, Real rho_s) {
  Gs4Second p;
  p.W1 = Real(1) / (1 + rho_s);
  p.W1L6 = (2 + rho_s - rho * rho_s) / ((1 + rho) * (1 + rho_s));
  p.l1 = 1;
  p.l2 = Real(0.5);
  p.l3 = Real(1) / ((1 + rho) * (1 + rho));
  p.l4 = 1;
  p.l5 = (3 - rho) / (2 * (1 + rho));
  p.W1L1 = p.W1;
  p.W2L2 = p.W1 / 2;
  p.W3L3 = p.W1 * p.l3;
  p.W1L4 = p.W1;
  p.W2L5 = p.W1 * p.l5;
  return p;
}

// The paper's eq. (46) applied literally to (x, v, a), with its typo lambda3 = 1/lambda5
// corrected to lambda3 = lambda5/2. Second order, but one root stays at -1 for omega dt -> infinity.
RHEOMPM_HD Gs4Second gs4_second_paper(Real rho, Real rho_s) {
  const Gs4First f = gs4_first(rho, rho_s);
  Gs4Second p;
  p.W1 = f.W1;
  p.W1L6 = f.W1L6;
  p.W1L4 = f.W1L4;
  p.W2L5 = f.W2L5;
  p.W1L1 = f.W1L4;
  p.W2L2 = f.W1L4 / 2;
  p.W3L3 = f.W2L5 / 2;
  p.l1 = 1;
  p.l2 = Real(0.5);
  p.l3 = f.l5 / 2;
  p.l4 = 1;
  p.l5 = f.l5;
  return p;
}

// Backward Euler on (x, v, a): a_{n+1} = F(x_{n+1}, v_{n+1}), v_{n+1} = v_n + dt a_{n+1},
// x_{n+1} = x_n + dt v_{n+1}.
RHEOMPM_HD Gs4Second backward_euler_second() { return {1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1}; }

// Symplectic Euler, the usual first-order MPM update, as an explicit GS4-II parameter set:
// a_{n+1} = F(x_n, v_n), v_{n+1} = v_n + dt a_{n+1}, x_{n+1} = x_n + dt v_{n+1}.
RHEOMPM_HD Gs4Second symplectic_euler_second() { return {0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1}; }

// Forward Euler in GS4-I variables, the stress update paired with symplectic Euler:
// u'_{n+1} = f(u_n), u_{n+1} = u_n + dt f(u_n).
RHEOMPM_HD Gs4First forward_euler_first() { return {0, 0, 1, 0, 1, 1}; }

// ---- First-order update formulas (T: any type with +, - and Real * T) ----
template <class T>
RHEOMPM_HD T gs4_predict(const Gs4First& p, const T& u, const T& udot, Real dt) {
  return u + (p.W1L4 * dt) * udot;
}
// Explicit increment of the rate from the rate f(u~) evaluated at the prediction.
template <class T>
RHEOMPM_HD T gs4_rate_increment(const Gs4First& p, const T& rate_at_prediction, const T& udot) {
  return (Real(1) / p.W1L6) * (rate_at_prediction - udot);
}
template <class T>
RHEOMPM_HD void gs4_update(const Gs4First& p, T& u, T& udot, const T& d_udot, Real dt) {
  u = u + (p.l4 * dt) * udot + (p.l5 * dt) * d_udot;
  udot = udot + d_udot;
}

// ---- Second-order update formulas ----
template <class T>
RHEOMPM_HD T gs4_predict_position(const Gs4Second& p, const T& x, const T& v, const T& a, Real dt) {
  return x + (p.W1L1 * dt) * v + (p.W2L2 * dt * dt) * a;
}
template <class T>
RHEOMPM_HD T gs4_predict_velocity(const Gs4Second& p, const T& v, const T& a, Real dt) {
  return v + (p.W1L4 * dt) * a;
}
// Explicit increment of the acceleration from F/M evaluated at the predicted state.
template <class T>
RHEOMPM_HD T gs4_acceleration_increment(const Gs4Second& p, const T& accel_at_prediction, const T& a) {
  return (Real(1) / p.W1L6) * (accel_at_prediction - a);
}
template <class T>
RHEOMPM_HD void gs4_update(const Gs4Second& p, T& x, T& v, T& a, const T& da, Real dt) {
  x = x + (p.l1 * dt) * v + (p.l2 * dt * dt) * a + (p.l3 * dt * dt) * da;
  v = v + (p.l4 * dt) * a + (p.l5 * dt) * da;
  a = a + da;
}

}  // namespace rheompm
