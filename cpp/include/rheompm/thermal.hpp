// Thermal material physics of the MPM (paper sec. 4.6): temperature-dependent viscosity mu(T), the
// solid phase (I_s = 1 below the melting point T_m, neo-Hookean stress, eq. 15) and latent heat
// (apparent heat capacity c + L delta(T - T_m), a hat of width melting_range, with the enthalpy
// H(T) = c T + L phi(T) that the particles conserve).
// Derivations and deviations: docs/derivations.md, "Thermal coupling and phase change".
#pragma once
#include <algorithm>
#include <cmath>

#include "rheompm/mat3.hpp"

namespace rheompm {

enum ViscosityLaw : int { kViscosityConstant = 0, kViscosityTable = 1, kViscosityCrossWLF = 2 };
constexpr int kMaxTablePoints = 16;

struct ThermalMaterial {
  Real k = 0, c = 1, ft = 1, tau = 0;  // conductivity, specific heat, F_T, C-F relaxation time
  bool has_solid = false;              // a solid phase below melting_point
  Real melting_point = 0;              // T_m
  Real shear_modulus = 0;              // G of the neo-Hookean solid
  Real latent_heat = 0;                // L per unit mass, released over T_m +- melting_range / 2
  Real melting_range = 0;              // full width of the hat delta (> 0 where latent_heat > 0)
  int law = kViscosityConstant;
  // Table: log(mu) linear in T between points (T ascending), constant beyond the ends.
  int table_size = 0;
  Real table_T[kMaxTablePoints] = {}, table_log_mu[kMaxTablePoints] = {};
  // Cross-WLF: eta0 = D1 exp(-A1 (T - T*)/(A2 + T - T*)), eta = eta0 / (1 + (eta0 rate / tau*)^(1 - n)).
  Real D1 = 0, A1 = 0, A2 = 0, T_star = 0, tau_star = 1, one_minus_n = 0;
};

// mu(T, shear rate) of the law, bounded by the law itself (docs/derivations.md, "mu(T)"): the table is
// constant beyond its ends; the Cross-WLF holds above its glass transition T* (where eta0 = D1), and a
// glass below T* keeps eta0(T*) = D1, a finite bound short of the WLF shift's divergence at T* - A2.
// mu_const: the material's mu, the value of the constant law.
RHEOMPM_HD Real law_viscosity(const ThermalMaterial& m, Real mu_const, Real T, Real shear_rate) {
  if (m.law == kViscosityTable) {
    const int n = m.table_size;
    if (T <= m.table_T[0]) return std::exp(m.table_log_mu[0]);
    if (T >= m.table_T[n - 1]) return std::exp(m.table_log_mu[n - 1]);
    int i = 0;
    while (T > m.table_T[i + 1]) ++i;
    const Real s = (T - m.table_T[i]) / (m.table_T[i + 1] - m.table_T[i]);
    return std::exp(m.table_log_mu[i] + s * (m.table_log_mu[i + 1] - m.table_log_mu[i]));
  }
  if (m.law == kViscosityCrossWLF) {
    const Real dT = std::max(T - m.T_star, Real(0));
    const Real eta0 = m.D1 * std::exp(-m.A1 * dT / (m.A2 + dT));
    const Real eta = eta0 / (1 + std::pow(eta0 * shear_rate / m.tau_star, m.one_minus_n));
    return std::isfinite(eta) ? eta : eta0;  // a non-finite rate: the zero-shear value
  }
  return mu_const;
}

// The viscosity a scheme uses: the law's, capped at cap. The explicit schemes pass the material's mu,
// the viscosity their viscous step limit rho dx^2 / (2 mu) is set with; the implicit ones, whose step
// does not depend on the viscosity, pass +inf (the law's own bound applies).
RHEOMPM_HD Real thermal_viscosity(const ThermalMaterial& m, Real mu_const, Real cap, Real T, Real shear_rate) {
  return std::min(law_viscosity(m, mu_const, T, shear_rate), cap);
}

// Shear rate sqrt(2 D:D) of the strain rate D.
RHEOMPM_HD Real shear_rate(const Sym3& D) { return std::sqrt(2 * ddot(D, D)); }

RHEOMPM_HD bool is_solid(const ThermalMaterial& m, Real T) { return m.has_solid && T < m.melting_point; }

// Deviatoric neo-Hookean stress G J^(-5/3) B', B = F F^T, B' = B - tr(B)/3 I (the pressure is the EOS's).
RHEOMPM_HD Sym3 neo_hookean_deviatoric(const Mat3& F, Real G) {
  Sym3 B;
  const int rows[6][2] = {{0, 0}, {1, 1}, {2, 2}, {0, 1}, {0, 2}, {1, 2}};
  for (int e = 0; e < 6; ++e) {
    const int r = rows[e][0], c = rows[e][1];
    B.s[e] = F(r, 0) * F(c, 0) + F(r, 1) * F(c, 1) + F(r, 2) * F(c, 2);
  }
  const Real third_tr = trace(B) / 3;
  for (int d = 0; d < 3; ++d) B.s[d] -= third_tr;
  return (G * std::pow(det3(F), Real(-5) / 3)) * B;
}

// Melt fraction phi(T): the integral of the hat delta of width w = melting_range centred on T_m,
// 0 below T_m - w/2, 1/2 at T_m, 1 above T_m + w/2 (piecewise quadratic, C^1).
RHEOMPM_HD Real melt_fraction(const ThermalMaterial& m, Real T) {
  const Real s = (T - m.melting_point) / m.melting_range + Real(0.5);
  if (s <= 0) return 0;
  if (s >= 1) return 1;
  return s <= Real(0.5) ? 2 * s * s : 1 - 2 * (1 - s) * (1 - s);
}

// Apparent heat capacity dH/dT = c + L delta(T - T_m), delta the hat of unit integral.
RHEOMPM_HD Real effective_heat_capacity(const ThermalMaterial& m, Real T) {
  if (!(m.latent_heat > 0)) return m.c;
  const Real s = (T - m.melting_point) / m.melting_range + Real(0.5);
  if (s <= 0 || s >= 1) return m.c;
  return m.c + m.latent_heat / m.melting_range * 4 * std::min(s, 1 - s);
}

// Specific enthalpy H(T) = c T + L phi(T).
RHEOMPM_HD Real enthalpy(const ThermalMaterial& m, Real T) {
  return m.latent_heat > 0 ? m.c * T + m.latent_heat * melt_fraction(m, T) : m.c * T;
}

// The inverse of H (strictly increasing since c > 0): closed form on each piece; the quadratic's
// root is written as 2 r / (b + sqrt(b^2 + 4 a r)), which has no cancellation for r >= 0.
RHEOMPM_HD Real temperature_of_enthalpy(const ThermalMaterial& m, Real H) {
  if (!(m.latent_heat > 0)) return H / m.c;
  const Real L = m.latent_heat, w = m.melting_range;
  const Real Ta = m.melting_point - w / 2, Tb = m.melting_point + w / 2;
  if (H <= m.c * Ta) return H / m.c;
  if (H >= m.c * Tb + L) return (H - L) / m.c;
  const Real b = m.c * w;  // H = c (Ta + w s) + 2 L s^2 on the lower half, s = (T - Ta) / w
  if (H <= m.c * m.melting_point + L / 2) {
    const Real r = H - m.c * Ta;
    return Ta + w * (2 * r / (b + std::sqrt(b * b + 8 * L * r)));
  }
  const Real r = m.c * Tb + L - H;  // upper half in u = 1 - s: H = c (Tb - w u) + L (1 - 2 u^2)
  return Tb - w * (2 * r / (b + std::sqrt(b * b + 8 * L * r)));
}

}  // namespace rheompm
