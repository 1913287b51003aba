// The explicit GS4 scheme (paper sec. 6.1, eqs. 30-45; symplectic Euler with its coefficients): its step as
// a phase list (ExplicitGs4Stepper::advance) and its own phases, the stresses at the predicted state with
// the force scatter, then the grid update abar = f/m + g; the semi-implicit schemes replace these two
// phases (implicit_step.cpp, partitioned_step.cpp).
#include <omp.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <map>
#include <stdexcept>
#include <string>

#include "mpm_solver.hpp"
#include "steppers.hpp"
#include "rheompm/bspline.hpp"
#include "rheompm/walls.hpp"
#include "solver_internal.hpp"

namespace rheompm {

// ---- the explicit step as its phases (paper sec. 6.1, eqs. 30-45) -------------------------------
void ExplicitGs4Stepper::advance(Real dt, StepReport& report) {
  state.grid_from_particles(dt);  // predict x~ (eq. 30), sort, P2G (eq. 31), v~ on the nodes
  stress_and_force(dt, report);   // stresses at the predicted state, sigma_NL, the force scatter (eqs. 32-35)
  if (!report.ok) return;
  if (state.heat_) state.solve_heat(dt, report);  // non-Fourier heat (sec. 6.1.2)
  if (!report.ok) return;
  grid_update(dt);                        // abar = f/m + g (eq. 36)
  state.apply_boundaries(dt);             // walls and colliders
  state.prepare_transfer_back(dt);        // the nodal GS4-II update (eqs. 37-41)
  state.particles_from_grid(dt, report);  // G2P (eqs. 42-45), collide, clamp
}

// The force of the state as it is (a step of length 0): Solver::initialize_rates takes f/m + g as the
// consistent initial acceleration, and the stress phase sets the initial rates of rho and sigma_NL.
void ExplicitGs4Stepper::initial_force(StepReport& report) {
  initializing_ = true;
  stress_and_force(0, report);
  initializing_ = false;
}

// ---- phase: gradients, F~, pressure, viscous stresses, sigma_NL update, force scatter ----------
// (eqs. 32-35 and the first half of eq. 36; sigma_NL is advanced per particle, see derivations)
void ExplicitGs4Stepper::stress_and_force(Real dt, StepReport& report) {
  PhaseTimer timer(state.phase_seconds_, kStress);
  const Gs4Second& g = state.params.dynamics;
  const Gs4First& gs = state.params.stress;
  const bool density_from_J = state.params.density_mode == kDensityFromJ;
  const Real c_x1 = g.W1L1 * dt, c_x2 = g.W2L2 * dt * dt;
  const HeatStepCoeffs heat_coeffs = heat_step_coeffs(state.params.heat, dt);
  int64_t bad = std::numeric_limits<int64_t>::max();
  std::string bad_what;
  const auto F_of = [&](size_t p) {
    Mat3 F;
    for (int e = 0; e < 9; ++e) F.m[e] = state.particles.F[9 * p + e];
    return F;
  };
  const bool surface_pressure = state.params.free_surface_pressure == kSurfacePressureNormalStress;
  if (surface_pressure) mark_free_surface_nodes();
  state.for_each_block_colored([&](uint32_t p) {
    const Stencil s = state.transfer_stencil(p);
    const Material& mat = state.materials_[state.particles.material[p]];
    // The temperature at t_{n+W1} (eq. 30) decides the phase and the viscosity.
    const Real T_pred = state.predicted_temperature(p, heat_coeffs);
    const bool solid = state.heat_ && is_solid(mat.thermal, T_pred);
    // Velocity gradient at t_{n+W1} (of v~_i = v_i + W1L4 dt a_i) and the gradient of the displacement
    // to x~ (W1L1 dt v_i + W2L2 dt^2 a_i), which gives the predicted density (and F~ for a solid).
    // Column c of each gradient is a sum of nodal vectors times gw[c] (Lanes).
    Lanes L_col[3] = {}, dF_col[3] = {};
    Real gws[27][3];  // weight gradients, reused by the force scatter below
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) {
        const Node* row = &state.nodes_[state.node_index(s.base[0] + i, s.base[1] + j, s.base[2])];
        const Real wij = s.w[0][i] * s.w[1][j], dwi_wj = s.dw[0][i] * s.w[1][j], wi_dwj = s.w[0][i] * s.dw[1][j];
        for (int k = 0; k < 3; ++k) {
          const Node& n = row[k];
          Real* gw = gws[9 * i + 3 * j + k];
          gw[0] = dwi_wj * s.w[2][k];
          gw[1] = wi_dwj * s.w[2][k];
          gw[2] = wij * s.dw[2][k];
          const Lanes vp = load_lanes(n.v_pred), ut = c_x1 * load_lanes(n.v) + c_x2 * load_lanes(n.a);
          for (int c = 0; c < 3; ++c) {
            L_col[c] += vp * gw[c];
            dF_col[c] += ut * gw[c];
          }
        }
      }
    Mat3 Lpred, dF;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) {
        Lpred(r, c) = L_col[c][r];
        dF(r, c) = dF_col[c][r];
      }
    if (state.carries_q_) state.store_heat_flux_convection(p, mat, Lpred, heat_coeffs);
    Real rho_pred;
    if (!density_from_J) {
      // The force takes the density at x~ by the grid's motion, rho~ = rho_n det(dx_n / dx~) (eos.hpp);
      // the continuity step itself follows in G2P, with the rate at the velocity of the step
      // (docs/derivations.md, "Continuity with the motion").
      rho_pred = density_at_prediction(state.particles.density[p], dF);
      if (initializing_) state.particles.density_rate[p] = -state.particles.density[p] * (Lpred(0, 0) + Lpred(1, 1) + Lpred(2, 2));
    } else {
      // J~ = det((I + dF) F_n) = det(I + dF) J_n: fluids need only the volume ratio of F~.
      rho_pred = mat.eos.rho0 / (det3(identity3() + dF) * state.particles.J[p]);
    }
    Real pressure = state.params.smooth_pressure ? state.pressure_smooth_[p] : tait_pressure(mat.eos, rho_pred);
    const Sym3 D = sym_part(Lpred);
    const ViscosityParams visc = state.predicted_viscosity(mat, T_pred, D);
    const Sym3 sl = local_viscous_stress(visc, D);
    Sym3 snl = zero_sym();
    if (has_nonlocal_stress(visc)) {
      Sym3 s_n, r_n;
      for (int c = 0; c < 6; ++c) {
        s_n.s[c] = state.particles.sigma_nl[6 * p + c];
        r_n.s[c] = state.particles.sigma_nl_rate[6 * p + c];
      }
      snl = gs4_predict(gs, s_n, r_n, dt);
      Sym3 rate;
      const int status = nonlocal_stress_rate(visc, snl, Lpred, rate);
      if (status != kStressOk) {
#pragma omp critical(rheompm_bad_stress)
        if (int64_t(p) < bad) {
          bad = p;
          bad_what = status == kStretchNonPositive ? "sigma_nl (backbone stretch Lambda^2 <= 0)"
                                                   : "sigma_nl (non-finite stress rate)";
        }
        return;
      }
      if (initializing_)
        r_n = rate;
      else
        gs4_update(gs, s_n, r_n, gs4_rate_increment(gs, rate, r_n), dt);
      for (int c = 0; c < 6; ++c) {
        state.particles.sigma_nl[6 * p + c] = s_n.s[c];
        state.particles.sigma_nl_rate[6 * p + c] = r_n.s[c];
      }
    }
    // Cauchy stress at t_{n+W1} (eqs. 15, 35): fluid -p I + sigma_L + sigma_NL, or the neo-Hookean
    // solid G J~^(-5/3) B~' - p I from F~ = (I + dF) F_n (eq. 32). sigma_l keeps the deviatoric part
    // that acts (for the outputs).
    const Sym3 dev = solid ? neo_hookean_deviatoric(matmul(identity3() + dF, F_of(p)), mat.thermal.shear_modulus)
                           : sl;
    Real normal[3];  // sec. 5.4: a free-surface particle's pressure from the zero normal traction
    if (surface_pressure && !solid && surface_normal(s, normal)) pressure = normal_stress_pressure(sl + snl, normal);
    for (int c = 0; c < 6; ++c) state.particles.sigma_l[6 * p + c] = dev.s[c];
    state.particles.pressure[p] = pressure;
    // Force f_i = -sum_p V_p sigma grad w with V_p = m_p / rho~_p.
    Sym3 sigma = solid ? dev : sl + snl;
    sigma.s[0] -= pressure;
    sigma.s[1] -= pressure;
    sigma.s[2] -= pressure;
    const Real vol = state.particles.mass[p] / rho_pred;  // = V0 J~ when the density comes from J
    // Viscous dissipation heats the liquid; the pressure's work is the EOS's (reversible) and the
    // neo-Hookean solid's is stored, so neither is a heat source.
    if (state.heat_ && state.params.viscous_heating) state.viscous_power_[p] = solid ? Real(0) : vol * ddot(sl + snl, D);
    Lanes vs_col[3];  // the columns of -V_p sigma, expanded once outside the stencil loop
    for (int c = 0; c < 3; ++c)
      vs_col[c] = Lanes{-vol * sym_at(sigma, 0, c), -vol * sym_at(sigma, 1, c), -vol * sym_at(sigma, 2, c), 0};
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) {
        Node* row = &state.nodes_[state.node_index(s.base[0] + i, s.base[1] + j, s.base[2])];
        for (int k = 0; k < 3; ++k) {
          const Real* gw = gws[9 * i + 3 * j + k];
          Node& n = row[k];
          const Lanes df = vs_col[0] * gw[0] + vs_col[1] * gw[1] + vs_col[2] * gw[2];
          for (int r = 0; r < 3; ++r) n.f[r] += df[r];
        }
      }
  });
  if (bad != std::numeric_limits<int64_t>::max()) {
    report.ok = false;
    report.particle = bad;
    report.quantity = bad_what;
  }
}

// Part of the stress phase with free_surface_pressure = "normal-stress": nodes with mass next to an empty
// node that is not in a wall or collider (on_free_surface).
void ExplicitGs4Stepper::mark_free_surface_nodes() {
  surface_node_.resize(state.nodes_.size());
  state.for_each_active_node([&](size_t i, Node& n) {
    surface_node_[i] = n.m > 0 && state.on_free_surface(i, [&](size_t nb) { return state.nodes_[nb].m > 0; });
  });
}

// A particle whose stencil holds a free-surface node is on the free surface; its normal is the gradient
// of the nodal mass there, sum_i m_i grad w_ip (inward; eq. 29 is even in n).
bool ExplicitGs4Stepper::surface_normal(const Stencil& s, Real normal[3]) const {
  bool surface = false;
  normal[0] = normal[1] = normal[2] = 0;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      for (int k = 0; k < 3; ++k) {
        const size_t idx = state.node_index(s.base[0] + i, s.base[1] + j, s.base[2] + k);
        const Real m = state.nodes_[idx].m;
        surface = surface || surface_node_[idx];
        normal[0] += m * s.dw[0][i] * s.w[1][j] * s.w[2][k];
        normal[1] += m * s.w[0][i] * s.dw[1][j] * s.w[2][k];
        normal[2] += m * s.w[0][i] * s.w[1][j] * s.dw[2][k];
      }
  return surface;
}

// ---- phase: the acceleration the algorithmic equation asks for (eq. 36) ------------------------
// abar = f/m + g is the right-hand side of a~ = a_n + W1L6 da at each node. Gravity is an
// acceleration: it is added after dividing the force by the mass.
void ExplicitGs4Stepper::grid_update(Real) {
  PhaseTimer timer(state.phase_seconds_, kGridUpdate);
  state.for_each_active_node([&](size_t, Node& n) {
    if (n.m <= 0) return;
    const Real inv_m = 1 / n.m;
    for (int a = 0; a < 3; ++a) n.abar[a] = n.f[a] * inv_m + state.params.gravity[a];
  });
}

}  // namespace rheompm
