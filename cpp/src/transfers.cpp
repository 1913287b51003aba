// The particle-grid transfers every scheme shares (paper sec. 6.1): the predicted positions x~, P2G of
// m, m v^n, m a^n (eq. 31), the nodal v^n, a^n, v~, and G2P of positions, velocities, F, density and
// temperature (eqs. 42-45) with the PIC/FLIP blend or APIC (docs/derivations.md, "APIC").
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
#include "rheompm/bspline.hpp"
#include "rheompm/walls.hpp"
#include "solver_internal.hpp"

namespace rheompm {

// ---- the first phases of every step: the particles' state to the grid --------------------------
void MpmState::grid_from_particles(Real dt) {
  predict(dt);
  sort_by_block();
  p2g(dt);
  normalize_grid(dt);
  if (params.smooth_pressure) smooth_pressures(dt);
  mark_collider_nodes();
  if (params.wall_ghosts) constrain_collider_state(dt);
}

// ---- the last phases of every step: the grid's motion back to the particles ----------------------
void MpmState::particles_from_grid(Real dt, StepReport& report) {
  g2p(dt, report);
  if (!report.ok) return;
  report.pushed = push_out_of_colliders();
  clamp_to_domain(report);
}

// ---- phase: predict the algorithmic position x~ (eq. 30) --------------------------------------
void MpmState::predict(Real dt) {
  PhaseTimer timer(phase_seconds_, kPredict);
  const size_t np = particles.size();
  x_pred_.resize(3 * np);
  block_of_.resize(np);
  if (carries_q_) q_convect_.resize(3 * np);
  if (heat_ && params.viscous_heating) viscous_power_.resize(np);
  const Gs4Second& g = params.dynamics;
  const bool smooth = params.smooth_pressure;
  if (smooth) pressure_smooth_.resize(np);
#pragma omp parallel for schedule(dynamic, kParticleChunk)
  for (int64_t p = 0; p < int64_t(np); ++p) {
    Real xp[3];
    for (int a = 0; a < 3; ++a)
      xp[a] = particles.x[3 * p + a] + g.W1L1 * dt * particles.v[3 * p + a] + g.W2L2 * dt * dt * particles.a[3 * p + a];
    place_for_transfer(p, xp);
    // The Tait pressure at the predicted density rho~ = rho + W1L4 dt rho' (what the stress phase uses),
    // transferred to the grid by P2G and back by smooth_pressures().
    if (smooth)
      pressure_smooth_[p] = tait_pressure(materials_[particles.material[p]].eos,
                                          gs4_predict(params.stress, particles.density[p], particles.density_rate[p], dt));
  }
}

// Part of normalize (smooth_pressure): each particle's force pressure is the grid's sum w p_i, with
// p_i = sum w m p / m_i (a mass-weighted average over about two cells): the particle-scale pressure
// noise of the weakly compressible liquid does not reach the forces (docs/validation.md, pressure).
void MpmState::smooth_pressures(Real) {
  const int64_t np = int64_t(particles.size());
#pragma omp parallel for schedule(dynamic, kParticleChunk)
  for (int64_t p = 0; p < np; ++p) {
    const Stencil s = transfer_stencil(p);
    Real sum = 0;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j)
        for (int k = 0; k < 3; ++k)
          sum += s.w[0][i] * s.w[1][j] * s.w[2][k] * nodes_[node_index(s.base[0] + i, s.base[1] + j, s.base[2] + k)].p_m;
    pressure_smooth_[p] = sum;
  }
}

// The transfer position of particle p (x~ in a step): kept within half a cell of the domain, since a
// prediction may leave it by a fraction of a cell and the stencil must stay on the grid; and its block.
void MpmState::place_for_transfer(size_t p, const Real xp[3]) {
  int blk[3];
  for (int a = 0; a < 3; ++a) {
    const Real lo = grid_.origin[a] - Real(0.5) * grid_.dx, hi = grid_.origin[a] + grid_.size[a] + Real(0.5) * grid_.dx;
    x_pred_[3 * p + a] = std::min(std::max(xp[a], lo), hi);
    blk[a] = static_cast<int>(std::floor((x_pred_[3 * p + a] - grid_origin_[a]) * inv_dx_ - Real(0.5))) / kBlock;
  }
  block_of_[p] = static_cast<uint32_t>((size_t(blk[0]) * blocks_[1] + blk[1]) * blocks_[2] + blk[2]);
}

// ---- phase: P2G of m, m v^n, m a^n at the predicted weights (eq. 31) ----------------
void MpmState::p2g(Real dt) {
  PhaseTimer timer(phase_seconds_, kP2G);
  for_each_active_node([](size_t, Node& n) { std::memset(static_cast<void*>(&n), 0, sizeof(Node)); });
  const bool apic = params.transfer == kTransferApic;
  const bool smooth = params.smooth_pressure && !pressure_smooth_.empty();
  for_each_block_colored([&](uint32_t p) {
    const Stencil s = transfer_stencil(p);
    // Copied to locals: stores to nodes could alias the particle arrays and force reloads.
    const Real m = particles.mass[p];
    // A node's m, v[3] and a[3] are contiguous: two 4-lane sums per node, m (v + C (x_i - x~_p)) after the
    // mass and m a followed by a zero lane (f[0], which the stress phase writes after this one).
    const Lanes mv1 = {Real(1), particles.v[3 * p], particles.v[3 * p + 1], particles.v[3 * p + 2]};
    const Lanes acc = {particles.a[3 * p], particles.a[3 * p + 1], particles.a[3 * p + 2], Real(0)};
    // APIC: the momentum of node i is m (v_p + C_p (x_i - x~_p)); off[a][c] = x_i - x~_p along a, and
    // C_col[c] column c of C_p in the lanes of v.
    Lanes C_col[3] = {};
    Real off[3][3] = {};
    if (apic) {
      for (int c = 0; c < 3; ++c) C_col[c] = Lanes{Real(0), particles.C[9 * p + c], particles.C[9 * p + 3 + c], particles.C[9 * p + 6 + c]};
      for (int a = 0; a < 3; ++a)
        for (int c = 0; c < 3; ++c) off[a][c] = grid_origin_[a] + (s.base[a] + c) * grid_.dx - x_pred_[3 * p + a];
    }
    const Real pm = smooth ? m * pressure_smooth_[p] : Real(0);  // the particle's own pressure here
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) {
        const Real wij = s.w[0][i] * s.w[1][j];
        const Lanes mv_ij = mv1 + C_col[0] * off[0][i] + C_col[1] * off[1][j];
        Node* row = &nodes_[node_index(s.base[0] + i, s.base[1] + j, s.base[2])];
        for (int k = 0; k < 3; ++k) {
          const Real wm = wij * s.w[2][k] * m;
          Node& n = row[k];
          store_lanes(&n.m, load_lanes(&n.m) + wm * (mv_ij + C_col[2] * off[2][k]));
          store_lanes(n.a, load_lanes(n.a) + wm * acc);
          n.p_m += wij * s.w[2][k] * pm;
        }
      }
  });
  if (heat_) p2g_heat(dt);
}

// ---- phase: momentum sums to nodal v^n, a^n, and the predicted v~ ------------------------------
void MpmState::normalize_grid(Real dt) {
  PhaseTimer timer(phase_seconds_, kNormalize);
  const Real c_v = params.dynamics.W1L4 * dt;
  for_each_active_node([&](size_t, Node& n) {
    if (n.m <= 0) return;
    const Real inv_m = 1 / n.m;
    n.p_m *= inv_m;
    for (int a = 0; a < 3; ++a) {
      n.v[a] *= inv_m;
      n.a[a] *= inv_m;
      n.v_pred[a] = n.v[a] + c_v * n.a[a];  // once per node rather than once per particle stencil
    }
  });
  if (params.wall_ghosts) constrain_grid_state(dt);
}

// Part of the grid update: each node keeps what G2P gathers, pre-blended so G2P reads few values.
// With the FLIP fraction alpha and the nodal increment da = (abar - a)/W1L6:
//   v <- (1 - alpha) v^{n+1},  a <- (1 - alpha) a^{n+1}   (the PIC parts, eq. 42)
//   f <- u = l1 dt v^n + l2 dt^2 a^n + l3 dt^2 da          (the displacement whose gradient updates F)
//   abar <- d = u - (W1L1 dt v^n + W2L2 dt^2 a^n)         (APIC, which reads no abar in G2P: the node's
//           displacement from the transfer configuration x~ to t_{n+1}, for the positions and C; d = u
//           where APIC moves particles from x^n, apic_from_prediction())
void MpmState::prepare_transfer_back(Real dt) {
  PhaseTimer timer(phase_seconds_, kGridUpdate);
  const Gs4Second& g = params.dynamics;
  const Real c1 = g.l1 * dt, c2 = g.l2 * dt * dt, c3 = g.l3 * dt * dt, pic = 1 - flip_fraction();
  // The velocity whose divergence advances the continuity density (docs/derivations.md, "Continuity with
  // the motion"): with APIC, GS4-II's algorithmic velocity including the step's increment,
  // v + W1L4 dt a + W2L5 dt da (symplectic Euler, whose force acts at t_n: the new velocity), which couples
  // the density to the step's force as GS4-II couples x to v; the PIC/FLIP blend keeps the explicit
  // v + W1L4 dt a, since its particles do not carry the nodal increment (taking it there costs the
  // second order of pure FLIP).
  const bool continuity = continuity_after_update();
  const bool with_increment = params.transfer == kTransferApic, symplectic = g.W1L4 == 0;
  const Real c4 = (with_increment && symplectic ? g.l4 : g.W1L4) * dt;
  const Real c5 = with_increment ? (symplectic ? g.l5 : g.W2L5) * dt : Real(0);
  const bool from_prediction = apic_from_prediction();  // the prediction x~ - x^n of eq. (30)
  const Real c_pred1 = from_prediction ? g.W1L1 * dt : Real(0), c_pred2 = from_prediction ? g.W2L2 * dt * dt : Real(0);
  for_each_active_node([&](size_t, Node& n) {
    if (n.m <= 0) return;
    for (int a = 0; a < 3; ++a) {
      const Real da = gs4_acceleration_increment(g, n.abar[a], n.a[a]);
      if (continuity) n.v_density[a] = n.v[a] + c4 * n.a[a] + c5 * da;
      n.f[a] = c1 * n.v[a] + c2 * n.a[a] + c3 * da;
      if (with_increment) n.abar[a] = n.f[a] - c_pred1 * n.v[a] - c_pred2 * n.a[a];
      n.v[a] = pic * (n.v[a] + g.l4 * dt * n.a[a] + g.l5 * dt * da);
      n.a[a] = pic * (n.a[a] + da);
    }
  });
}

// ---- phase: G2P with PIC/FLIP blend, positions and F (eqs. 42-45) ------------------------------
void MpmState::g2p(Real dt, StepReport& report) {
  PhaseTimer timer(phase_seconds_, kG2P);
  const Gs4Second& g = params.dynamics;
  const Real alpha = flip_fraction();
  const bool apic = params.transfer == kTransferApic, from_prediction = apic_from_prediction();
  const Real c_apic = 4 * inv_dx_ * inv_dx_;  // D_p^-1 of the quadratic B-spline, D_p = dx^2/4 I
  const Real c1 = g.l1 * dt, c2 = g.l2 * dt * dt, c3 = g.l3 * dt * dt;
  // The explicit step's continuity (GS4-I with the rate at the velocity v_density of the step, see
  // prepare_transfer_back); the semi-implicit schemes integrate it in their solve.
  const bool kinematic_density = continuity_after_update();
  const HeatStepCoeffs heat_coeffs = heat_step_coeffs(params.heat, dt);
  const size_t np = particles.size();
  Real max_speed2 = 0, min_J = std::numeric_limits<Real>::max(), max_c = 0, max_eta = 0, max_move2 = 0;
  int64_t bad = std::numeric_limits<int64_t>::max(), far = bad;
#pragma omp parallel for schedule(dynamic, kParticleChunk) reduction(max : max_speed2, max_c, max_eta, max_move2) reduction(min : min_J, bad, far)
  for (int64_t p = 0; p < int64_t(np); ++p) {
    const Stencil s = transfer_stencil(p);
    Lanes gv = {}, ga = {}, gabar = {}, dF_col[3] = {};  // sums of w v, w a, w abar (APIC: w d); dF by column
    Lanes B_col[3] = {}, Vd_col[3] = {};  // by column: B = sum w v_i^{n+1} (x_i - x~_p)^T, sum w v_i^{n+1} d_i^T (APIC)
    Real off[3][3], eta_sum = 0;     // eta_sum = sum (w / m_i) grad w . (x_i - x~_p) (APIC)
    Real div_v = 0;                  // div of the velocity the continuity takes (v_density)
    if (apic)
      for (int a = 0; a < 3; ++a)
        for (int c = 0; c < 3; ++c) off[a][c] = grid_origin_[a] + (s.base[a] + c) * grid_.dx - x_pred_[3 * p + a];
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) {
        const Node* row = &nodes_[node_index(s.base[0] + i, s.base[1] + j, s.base[2])];
        const Real wij = s.w[0][i] * s.w[1][j], dwi_wj = s.dw[0][i] * s.w[1][j], wi_dwj = s.w[0][i] * s.dw[1][j];
        for (int k = 0; k < 3; ++k) {
          const Node& n = row[k];
          const Real w = wij * s.w[2][k];
          const Real gw[3] = {dwi_wj * s.w[2][k], wi_dwj * s.w[2][k], wij * s.dw[2][k]};
          gv += w * load_lanes(n.v);
          ga += w * load_lanes(n.a);
          gabar += w * load_lanes(n.abar);
          const Lanes f = load_lanes(n.f);
          for (int c = 0; c < 3; ++c) dF_col[c] += f * gw[c];
          if (kinematic_density) div_v += n.v_density[0] * gw[0] + n.v_density[1] * gw[1] + n.v_density[2] * gw[2];
          if (apic) {
            if (n.m > 0) eta_sum += w / n.m * (gw[0] * off[0][i] + gw[1] * off[1][j] + gw[2] * off[2][k]);
            const Lanes wv = w * load_lanes(n.v);
            B_col[0] += wv * off[0][i];
            B_col[1] += wv * off[1][j];
            B_col[2] += wv * off[2][k];
            if (from_prediction)
              for (int c = 0; c < 3; ++c) Vd_col[c] += wv * n.abar[c];
          }
        }
      }
    Mat3 dF;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) dF(r, c) = dF_col[c][r];
    if (apic) {
      Mat3 B, Vd;
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) B(r, c) = B_col[c][r], Vd(r, c) = Vd_col[c][r];
      // Jiang et al. (2015, eq. 19 there): the rotation part of B from the offsets at t_{n+1},
      // x_i + d_i - x_p^{n+1} = (x_i - x~_p) + (d_i - sum w d), so that G2P hands the particles the angular
      // momentum sum m_i (x_i + d_i) x v_i^{n+1} of the moved nodes (docs/derivations.md, "APIC"). With
      // symplectic Euler d_i = dt v_i^{n+1} and the correction vanishes.
      for (int r = 0; r < 3 && from_prediction; ++r)
        for (int c = 0; c < r; ++c) {
          const Real spin = Real(0.5) * ((Vd(r, c) - gv[r] * gabar[c]) - (Vd(c, r) - gv[c] * gabar[r]));
          B(r, c) += spin;
          B(c, r) -= spin;
        }
      for (int e = 0; e < 9; ++e) particles.C[9 * p + e] = c_apic * B.m[e];
      max_eta = std::max(max_eta, particles.mass[p] * eta_sum / 3);
    }
    Real* x = &particles.x[3 * p];
    Real* v = &particles.v[3 * p];
    Real* acc = &particles.a[3 * p];
    Real speed2 = 0, move2 = 0;
    bool finite = true;
    for (int r = 0; r < 3; ++r) {
      // The particle's own GS4 increment: its algorithmic equation a~_p = G2P(abar) (see
      // docs/derivations.md: interpolating the nodal increments instead breaks second order).
      const Real da = apic ? Real(0) : gs4_acceleration_increment(g, gabar[r], acc[r]);
      // eq. 45 on the particle's state; APIC carries the particle from its transfer position x~ with the
      // grid's motion from there, x^{n+1} = x~ + sum w d (docs/derivations.md, "APIC"), or from x^n by sum w u.
      const Real move = !apic ? c1 * v[r] + c2 * acc[r] + c3 * da
                              : (from_prediction ? x_pred_[3 * p + r] - x[r] : Real(0)) + gabar[r];
      x[r] += move;
      move2 += move * move;
      v[r] = gv[r] + alpha * (v[r] + g.l4 * dt * acc[r] + g.l5 * dt * da);  // eqs. 42-44
      acc[r] = ga[r] + alpha * (acc[r] + da);
      speed2 += v[r] * v[r];
      finite = finite && std::isfinite(x[r]) && std::isfinite(v[r]) && std::isfinite(acc[r]);
    }
    // J_{n+1} = det(I + dF) J_n = det F_{n+1}: a liquid needs only the volume ratio, and F itself is
    // carried only where a material can be solid (its neo-Hookean stress; docs/outputs.md).
    const Real J = det3(identity3() + dF) * particles.J[p];
    Mat3 F1;
    if (particles.carries_F) {
      Mat3 Fn;
      for (int e = 0; e < 9; ++e) Fn.m[e] = particles.F[9 * p + e];
      F1 = matmul(identity3() + dF, Fn);
    }
    const Material& mat = materials_[particles.material[p]];
    if (heat_) {
      g2p_heat(p, s, heat_coeffs);
      // A fluid particle of a material that can solidify keeps only the volume part of F, so that
      // it solidifies stress-free (docs/derivations.md, "Thermal coupling and phase change").
      if (mat.thermal.has_solid && !is_solid(mat.thermal, particles.T[p]) && J > 0) {
        const Real iso = std::cbrt(J);
        F1 = zero3();
        F1(0, 0) = F1(1, 1) = F1(2, 2) = iso;
      }
    }
    if (particles.carries_F)
      for (int e = 0; e < 9; ++e) particles.F[9 * p + e] = F1.m[e];
    particles.J[p] = J;
    if (params.density_mode == kDensityFromJ)
      particles.density[p] = mat.eos.rho0 / J;
    else if (kinematic_density)
      continuity_update(params.stress, particles.density[p], particles.density_rate[p], div_v, dt);
    finite = finite && std::isfinite(J) && J > 0;
    // A particle that moved more than a cell broke the CFL condition the transfers rest on (its stencil
    // no longer overlaps the one it left); the step is failed, not clamped into the domain.
    if (!finite) bad = std::min(bad, p);
    if (!(move2 <= grid_.dx * grid_.dx)) far = std::min(far, p);
    max_speed2 = std::max(max_speed2, speed2);
    max_move2 = std::max(max_move2, move2);
    min_J = std::min(min_J, J);
    max_c = std::max(max_c, tait_sound_speed(mat.eos, particles.density[p]));
  }
  report.max_speed = std::sqrt(max_speed2);
  report.min_J = min_J;
  report.max_sound_speed = max_c;
  report.max_affine_isolation = max_eta;
  if (bad != std::numeric_limits<int64_t>::max() && report.ok) {
    report.ok = false;
    report.particle = bad;
    const Real J = particles.J[bad];
    report.quantity = (std::isfinite(J) && !(J > 0)) ? "J (volume ratio <= 0: the particle inverted)"
                                                      : "x/v/a (non-finite position, velocity or acceleration)";
  } else if (far != std::numeric_limits<int64_t>::max() && report.ok) {
    report.ok = false;
    report.particle = far;
    report.quantity = "displacement (a particle moved " + cells_text(std::sqrt(max_move2) * inv_dx_) +
                      " cells in one step: the CFL condition is broken)";
  }
}

// T and T' of particle p from the solved nodes. T' is a derived quantity and is interpolated (PIC);
// T is FLIP by the nodal increment, blended with PIC by the thermal FLIP fraction alpha:
//   T = (1 - alpha) sum w T_i^{n+1} + alpha (T_p + sum w (T_i^{n+1} - T_i^n)).
// Fixed-temperature nodes give their value in the FLIP part (their increment would be a jump each
// step), so particles touching a hot pan take its temperature. Both forms conserve sum m c T with
// the m c-weighted P2G (docs/derivations.md, "Thermal coupling and phase change").
// Latent heat (any material): the transferred quantity is the conserved one, the specific enthalpy,
// as FLIP transfers velocity for momentum: H_p += sum w Q_i / M_i over the free nodes (PIC: the
// nodes' new sum w m H / M), so sum m H changes by sum Q_i exactly, the grid's heat change; then
// T = H^-1. Taking Q as c_eff(T_p) sum w dT_i instead gave a mushy particle c_eff / c times its
// neighbours' share (stripes, T far above the wall's). Fixed nodes mix H towards the wall's
// (w_fixed = 1 gives exactly the wall's T). T' is the interpolated heat power per unit mass
// sum w rho_c_i h^3 T'_i / M_i over the particle's new c_eff.
void MpmState::g2p_heat(size_t p, const Stencil& s, const HeatStepCoeffs& c) {
  const HeatGrid& h = *heat_;
  const ThermalMaterial& tm = materials_[particles.material[p]].thermal;
  const Real alpha = params.heat_flip;
  Real& Tp = particles.T[p];
  if (latent_) {
    const Real vol = grid_.dx * grid_.dx * grid_.dx;
    Real power = 0, H_pic = 0, dH = 0, w_fixed = 0, H_fixed = 0;
    for_each_heat_corner(s, [&](size_t idx, Real w) {
      if (h.fixed[idx]) {
        w_fixed += w;
        H_fixed += w * enthalpy(tm, h.T[idx]);
      } else if (h.active[idx]) {  // an empty node (weight 0 at the stencil's edge) has no mass
        power += w * h.rho_c[idx] * vol * h.T_rate[idx] / node_m_[idx];
        H_pic += w * node_H_[idx];
        dH += w * node_dH_[idx];
      }
    });
    const Real H = H_fixed + (1 - alpha) * H_pic + alpha * ((1 - w_fixed) * enthalpy(tm, Tp) + dH);
    Tp = temperature_of_enthalpy(tm, H);
    particles.T_rate[p] = power / effective_heat_capacity(tm, Tp);
  } else {
    // The particle's own GS4-I step of dT_p/dt = G2P(rbar) (docs/derivations.md, "Temperature on the
    // particles"): rbar_i = T'_i + W1L6 dT'_i is the nodal right-hand side the solve balanced, and the
    // particle's rate increment is (G2P(rbar) - T'_p) / W1L6, as for the acceleration. The shares of
    // fixed-temperature nodes take their temperature (walls and colliders hold it).
    Real T = 0, rate = 0, rbar = 0, w_fixed = 0, T_fixed = 0;
    for_each_heat_corner(s, [&](size_t idx, Real w) {
      T += w * h.T[idx];
      rate += w * h.T_rate[idx];
      if (h.fixed[idx]) {
        w_fixed += w;
        T_fixed += w * h.T[idx];
      } else {
        rbar += w * (heat_rate0_[idx] + c.rate * (h.T_rate[idx] - heat_rate0_[idx]) - heat_defect_[idx]);
      }
    });
    Real& rate_p = particles.T_rate[p];
    const Real d_rate = (rbar - rate_p) / c.rate;
    const Real T_own = Tp + c.l4dt * rate_p + c.l5dt * d_rate;
    Tp = (1 - alpha) * T + alpha * ((1 - w_fixed) * T_own + T_fixed);
    rate_p = (1 - alpha) * rate + alpha * (rate_p + d_rate);
  }
  if (!carries_q_) return;
  // q_NL the same way from its faces, then the explicit upper-convected part: the GS4-I rate
  // increment of tau q' + q = ... + tau L~ q^p is the grid's plus tau L~ q^p / (tau W1L6 + W2L5 dt).
  const Real tau = tm.tau;
  for (int d = 0; d < 3; ++d) {
    const Stencil f = transfer_stencil(p, d);
    Real q = 0, qr = 0, dq = 0;
    for_each_heat_corner(f, [&](size_t slot, Real w) {
      const size_t fi = 3 * slot + d;
      q += w * h.q[fi];
      qr += w * h.q_rate[fi];
      dq += w * (h.q[fi] - heat_q0_[fi]);
    });
    const Real convect = tau > 0 ? tau * q_convect_[3 * p + d] / heat_q_denominator(c, tau) : 0;
    Real& qp = particles.q_nl[3 * p + d];
    qp = (1 - alpha) * q + alpha * (qp + dq) + c.l5dt * convect;
    particles.q_nl_rate[3 * p + d] = qr + convect;
  }
}

}  // namespace rheompm
