// The semi-implicit MPM schemes (paper sec. 5.1-5.2, eqs. 16-22 and 54-55; derivation in
// docs/derivations.md, "Implicit schemes"). They replace the explicit stress and grid-update phases:
//
//   coefficients  per particle, the algorithmic stress as an affine function of the nodal
//                 algorithmic velocity w: sigma~ = s0 + 2 mu D(w) + bulk tr D(w) I (viscous,
//                 polymer stress with its upper-convected part explicit, and the linearized Tait
//                 pressure), V = m / rho~ at the prediction
//   unknowns      one unknown w_i per node with mass; walls and colliders prescribe w (sticky) or
//                 its normal part (slip; separate where the prediction moves into the solid);
//                 ghost nodes mirror their images (w_g = sign w_image, eliminated)
//   solve         (c_m M + K) w = c_m M v~ + M (g - a) - sum_p V s0 grad w with c_m = W1L6 / (W2L5 dt),
//                 matrix free, PCG preconditioned by 3x3 block Jacobi plus a coarse-grid correction by
//                 multigrid V-cycles (or block Jacobi alone); then once more with the
//                 consistent-mass defect M (S - I) abar on the right (implicit_smoothing_defect;
//                 PIC/FLIP only: APIC carries v^{n+1} back itself)
//   finish        abar_i = a_i + W1L6 (w_i - v~_i) / (W2L5 dt) on the nodes, the same quantity the
//                 explicit grid update leaves, so boundaries, G2P and the positions run unchanged;
//                 sigma_NL, the density and the outputs of each particle from D(w)
//
// With the GS4-II parameters of backward Euler (all ones) w = v^{n+1} and the solve is the
// backward-Euler viscous step; with the scene's GS4 parameters it is the single-solve GS4 scheme.
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <string>

#include "mpm_solver.hpp"
#include "solver_internal.hpp"
#include "steppers.hpp"
#include "rheompm/bspline.hpp"
#include "rheompm/heat.hpp"
#include "rheompm/stress_step.hpp"

namespace rheompm {

// ---- the semi-implicit step (BE or GS4) as its phases (paper secs. 5.1-5.2, appendix D) --------
void SemiImplicitStepper::advance(Real dt, StepReport& report) {
  state.grid_from_particles(dt);          // predict x~, sort, P2G, v~ on the nodes
  implicit_stress_and_force(dt, report);  // the linear solve for the algorithmic velocity; abar on the nodes
  if (!report.ok) return;
  if (state.heat_) state.solve_heat(dt, report);
  if (!report.ok) return;
  state.apply_boundaries(dt);
  state.prepare_transfer_back(dt);        // the nodal GS4-II update
  state.particles_from_grid(dt, report);  // G2P, collide, clamp
}

namespace {
// Below this ratio of the viscous operator's diagonal to the mass term's, "multigrid" is block Jacobi
// (measured: equal iterations at a ratio of 6, a third fewer at 23; the droplet scenes run at 3-4).
constexpr Real kMultigridStiffness = 8;

// Inverse of a symmetric positive definite 3x3 matrix (xx, yy, zz, xy, xz, yz).
inline void invert_sym3(const Real m[6], Real out[6]) {
  const Real xx = m[0], yy = m[1], zz = m[2], xy = m[3], xz = m[4], yz = m[5];
  const Real c0 = yy * zz - yz * yz, c1 = xz * yz - xy * zz, c2 = xy * yz - xz * yy;
  const Real det = xx * c0 + xy * c1 + xz * c2;
  const Real inv = 1 / det;
  out[0] = c0 * inv;
  out[1] = (xx * zz - xz * xz) * inv;
  out[2] = (xx * yy - xy * xy) * inv;
  out[3] = c1 * inv;
  out[4] = c2 * inv;
  out[5] = (xy * xz - xx * yz) * inv;
}
}  // namespace

// ---- phase: per-particle coefficients of the linearized algorithmic stress -------------------
// Returns false (and fills report) when a non-local stress rate cannot be evaluated. Without the
// pressure (the partitioned scheme, whose pressure comes from its Poisson solve) bulk = p0 = 0.
bool SemiImplicitStepper::implicit_coefficients(Real dt, bool with_pressure, StepReport& report) {
  ImplicitWork& w = implicit_;
  const size_t np = state.particles.size();
  w.vol.resize(np);
  w.mu.resize(np);
  w.bulk.resize(np);
  w.p0.resize(np);
  w.s0.resize(6 * np);
  w.ds0.resize(6 * np);
  w.ds_gain.resize(np);
  w.mu_local.resize(np);
  w.solid.resize(np);
  const Gs4Second& g = state.params.dynamics;
  const Gs4First& gs = state.params.stress;
  const bool density_from_J = state.params.density_mode == kDensityFromJ;
  const Real c_x1 = g.W1L1 * dt, c_x2 = g.W2L2 * dt * dt;
  const HeatStepCoeffs heat_coeffs = heat_step_coeffs(state.params.heat, dt);
  // The algorithmic value of a GS4-I quantity is u~ = u_pred + W2L5 dt du', du' = (rate - u'_n) / W1L6.
  const Real s_gain = gs.W2L5 * dt;
  int64_t bad = std::numeric_limits<int64_t>::max();
  std::string bad_what;
#pragma omp parallel for schedule(static)
  for (int64_t p = 0; p < int64_t(np); ++p) {
    const Stencil s = state.transfer_stencil(p);
    const Material& mat = state.materials_[state.particles.material[p]];
    const Real T_pred = state.predicted_temperature(p, heat_coeffs);
    const bool solid = state.heat_ && is_solid(mat.thermal, T_pred);
    const bool need_dF = density_from_J || solid;
    Mat3 Lpred = zero3(), dF = zero3();
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j)
        for (int k = 0; k < 3; ++k) {
          const Node& n = state.nodes_[state.node_index(s.base[0] + i, s.base[1] + j, s.base[2] + k)];
          Real gw[3];
          weight_gradient(s, i, j, k, gw);
          for (int r = 0; r < 3; ++r)
            for (int c = 0; c < 3; ++c) {
              Lpred(r, c) += n.v_pred[r] * gw[c];
              if (need_dF) dF(r, c) += (c_x1 * n.v[r] + c_x2 * n.a[r]) * gw[c];
            }
        }
    if (state.carries_q_) state.store_heat_flux_convection(p, mat, Lpred, heat_coeffs);
    // Density at the algorithmic state, linear in div w: rho~ = rho_a - beta div w, about the
    // prediction rho_e (within O(dt^2) of rho~, so V = m / rho_e and the EOS is expanded there).
    const Real div_pred = Lpred(0, 0) + Lpred(1, 1) + Lpred(2, 2);
    Real rho_e, rho_a, beta;
    if (!density_from_J) {
      // Continuity, GS4-I as in the explicit step: drho' = (-rho_pred div w - rho'_n) / W1L6.
      rho_e = gs4_predict(gs, state.particles.density[p], state.particles.density_rate[p], dt);
      rho_a = rho_e - s_gain * state.particles.density_rate[p] / gs.W1L6;
      beta = s_gain * rho_e / gs.W1L6;
    } else {
      // J~ grows with the displacement W3L3 dt^2 da = (W3L3 dt / W2L5)(w - v~) beyond the prediction.
      rho_e = mat.eos.rho0 / (det3(identity3() + dF) * state.particles.J[p]);
      const Real gamma = g.W3L3 * dt / g.W2L5;
      rho_a = rho_e * (1 + gamma * div_pred);
      beta = rho_e * gamma;
    }
    const Real c = with_pressure ? tait_sound_speed(mat.eos, rho_e) : Real(0);
    const Real p0 = with_pressure ? tait_pressure(mat.eos, rho_e) + c * c * (rho_a - rho_e) : Real(0);
    const Sym3 D = sym_part(Lpred);
    const ViscosityParams visc = state.predicted_viscosity(mat, T_pred, D);
    // Without the Tait pressure (the partitioned scheme, incompressible) the polymer sees the isochoric part
    // of the gradient: a particle's divergence there is what the per-cell constraint leaves, not a
    // compression (docs/derivations.md, "The polymer sees the projected, isochoric motion").
    const Mat3 Lpoly = with_pressure ? Lpred : isochoric_part(Lpred);
    Real mu_eff = solid ? Real(0) : visc.fv * visc.mu;
    Sym3 s0 = solid ? neo_hookean_deviatoric(matmul(identity3() + dF, [&] {
      Mat3 F;
      for (int e = 0; e < 9; ++e) F.m[e] = state.particles.F[9 * p + e];
      return F;
    }()), mat.thermal.shear_modulus)
                    : zero_sym();
    Sym3 ds0 = zero_sym();
    Real ds_gain = 0;
    if (!solid && has_nonlocal_stress(visc)) {
      // sigma_NL' = E + 2 G0 D(w) - k sigma~_NL: the relaxation rate k = f(s_pred) / lambda_b is
      // implicit (for the XPP the scalar f frozen at the prediction), the rest E (upper-convected,
      // anisotropy and stretch terms) explicit at the prediction.
      Sym3 sn, rn;
      for (int q = 0; q < 6; ++q) {
        sn.s[q] = state.particles.sigma_nl[6 * p + q];
        rn.s[q] = state.particles.sigma_nl_rate[6 * p + q];
      }
      const Sym3 spred = gs4_predict(gs, sn, rn, dt);
      Sym3 rate;
      const int status = nonlocal_stress_rate(visc, spred, Lpoly, rate);
      if (status != kStressOk) {
#pragma omp critical(rheompm_bad_implicit_stress)
        if (p < bad) {
          bad = p;
          bad_what = status == kStretchNonPositive ? "sigma_nl (backbone stretch Lambda^2 <= 0)"
                                                   : "sigma_nl (non-finite stress rate)";
        }
        continue;
      }
      Real f = 1;
      if (visc.model == kXPP) {
        // f of nonlocal_stress_rate from its isotropic term G0 (f - 1) / lambda_b: the rate of a
        // zero velocity gradient at the same stress, traced against I, gives it back exactly.
        Sym3 r0;
        nonlocal_stress_rate(visc, spred, zero3(), r0);
        const Real tr_rest = trace(r0), tr_s = trace(spred), tr_ss = trace(square(spred));
        // tr r0 = -(f tr s + alpha/G0 tr(s.s) + 3 G0 (f - 1)) / lambda_b
        f = (-tr_rest * visc.lambda_b - visc.alpha / visc.g0 * tr_ss + 3 * visc.g0) / (tr_s + 3 * visc.g0);
        f = std::max(f, Real(0));
      }
      const Real k = f / visc.lambda_b;
      const Sym3 E = rate - (2 * visc.g0) * sym_part(Lpoly) + k * spred;
      const Real den = gs.W1L6 + k * s_gain;
      ds0 = (1 / den) * (E - k * spred - rn);
      ds_gain = 2 * visc.g0 / den;
      s0 = spred + s_gain * ds0;
      mu_eff += s_gain * visc.g0 / den;
    }
    w.vol[p] = state.particles.mass[p] / rho_e;
    w.mu[p] = mu_eff;
    w.mu_local[p] = solid ? Real(0) : visc.fv * visc.mu;
    w.solid[p] = solid;
    w.bulk[p] = c * c * beta;
    w.p0[p] = p0;
    w.ds_gain[p] = ds_gain;
    for (int q = 0; q < 3; ++q) s0.s[q] -= p0;
    for (int q = 0; q < 6; ++q) {
      w.s0[6 * p + q] = s0.s[q];
      w.ds0[6 * p + q] = ds0.s[q];
    }
  }
  if (bad != std::numeric_limits<int64_t>::max()) {
    report.ok = false;
    report.particle = bad;
    report.quantity = bad_what;
    return false;
  }
  return true;
}

// ---- phase: the unknowns, their constraints and the preconditioner blocks --------------------
void SemiImplicitStepper::implicit_unknowns(Real dt) {
  ImplicitWork& w = implicit_;
  const Gs4Second& g = state.params.dynamics;
  if (w.dof_of.size() != state.nodes_.size()) w.dof_of.assign(state.nodes_.size(), -1);
  for (const uint32_t i : w.node_of) w.dof_of[i] = -1;
  w.node_of.clear();
  for (const uint32_t b : state.active_blocks_) {  // serial: the numbering is the same for any thread count
    const int bz = int(b % state.blocks_[2]), by = int((b / state.blocks_[2]) % state.blocks_[1]), bx = int(b / (size_t(state.blocks_[2]) * state.blocks_[1]));
    for (int i = bx * kBlock; i < std::min(state.n_[0], (bx + 1) * kBlock); ++i)
      for (int j = by * kBlock; j < std::min(state.n_[1], (by + 1) * kBlock); ++j)
        for (int k = bz * kBlock; k < std::min(state.n_[2], (bz + 1) * kBlock); ++k) {
          const size_t idx = state.node_index(i, j, k);
          if (state.nodes_[idx].m > 0) {
            w.dof_of[idx] = int32_t(w.node_of.size());
            w.node_of.push_back(uint32_t(idx));
          }
        }
  }
  const int64_t nd = int64_t(w.node_of.size());
  w.fix.assign(nd, 0);
  w.frictional.assign(nd, 0);
  w.normal.assign(3 * nd, 0);
  w.wfix.assign(3 * nd, 0);
  w.mass.resize(nd);
  w.rhs.assign(3 * nd, 0);
  w.x.resize(3 * nd);
  const Real c_m = g.W1L6 / (g.W2L5 * dt);
  // A prescribed end velocity v1 fixes w = v~ + W2L5 dt da with da = (v1 - v - l4 dt a) / (l5 dt).
  const Real ratio = g.W2L5 / g.l5;
#pragma omp parallel for schedule(static)
  for (int64_t d = 0; d < nd; ++d) {
    const size_t i = w.node_of[d];
    const Node& n = state.nodes_[i];
    w.mass[d] = c_m * n.m;
    Real* x = &w.x[3 * d];
    for (int a = 0; a < 3; ++a) x[a] = n.v_pred[a];
    const int b = state.ghost_of_[i] ? 0 : state.constrained_[i];  // a ghost mirrors its image (below), as in apply_boundaries
    const int c = state.colliders_.empty() || state.ghost_of_[i] ? 0 : state.collider_of_[i];
    if (!b && !c) continue;
    // The collider (checked after the wall in apply_boundaries) decides where both act; where walls
    // meet, every wall of the node's set acts (as in apply_boundaries): a sticky one fixes all, two
    // slip (or closing separate) walls leave their common tangent, three fix all.
    int type = kContactSlip;
    Real normal[3], vs[3] = {0, 0, 0};
    uint8_t fix = 0;
    bool frictional = false;  // a closing separate contact with friction acts (a sticky one leaves nothing to rub)
    // Separate contacts act where v~ moves into the solid, or where the solve without them moved
    // v^{n+1} into it (held: implicit_hold_contacts).
    const bool held = !w.held.empty() && w.held[d];
    const auto closing = [&](const Real* nv) {
      return held || (n.v_pred[0] - vs[0]) * nv[0] + (n.v_pred[1] - vs[1]) * nv[1] + (n.v_pred[2] - vs[2]) * nv[2] < 0;
    };
    if (c) {
      const Collider& col = state.colliders_[c - 1];
      const Real xi[3] = {state.node_position(i, 0), state.node_position(i, 1), state.node_position(i, 2)};
      col.sdf(xi, Real(0.5) * state.grid_.dx, normal);
      col.velocity_at(xi, vs);
      type = col.type;
      if (type != kContactSeparate || closing(normal)) fix = type == kContactSticky ? 2 : 1;
      frictional = fix && type == kContactSeparate && col.friction > 0;
    } else {
      const uint16_t set = state.wall_set_of_[i];
      for (uint32_t q = state.wall_set_start_[set]; q < state.wall_set_start_[set + 1] && fix != 2; ++q) {
        const Boundary& wall = state.boundaries_[state.wall_set_walls_[q]];
        if (wall.type == kContactSeparate && !closing(wall.normal)) continue;
        frictional = frictional || (wall.type == kContactSeparate && wall.friction > 0);
        if (wall.type == kContactSticky) {
          fix = 2;
          frictional = false;
        } else if (fix == 0) {
          fix = 1;
          for (int a = 0; a < 3; ++a) normal[a] = wall.normal[a];
        } else if (fix == 3) {  // normal holds the free tangent: a wall across it fixes all
          const Real* m = wall.normal;
          if (std::abs(normal[0] * m[0] + normal[1] * m[1] + normal[2] * m[2]) > Real(1e-6)) fix = 2;
        } else {
          const Real* m = wall.normal;  // a second normal: the free direction is along both walls
          const Real t[3] = {normal[1] * m[2] - normal[2] * m[1], normal[2] * m[0] - normal[0] * m[2],
                             normal[0] * m[1] - normal[1] * m[0]};
          const Real len = std::sqrt(t[0] * t[0] + t[1] * t[1] + t[2] * t[2]);
          if (len < Real(1e-6)) continue;  // parallel walls: the same constraint
          fix = 3;
          for (int a = 0; a < 3; ++a) normal[a] = t[a] / len;
        }
      }
    }
    if (!fix) continue;
    w.fix[d] = fix;
    w.frictional[d] = frictional;
    Real* wf = &w.wfix[3 * d];
    for (int a = 0; a < 3; ++a) {
      w.normal[3 * d + a] = fix == 2 ? Real(0) : normal[a];
      wf[a] = n.v_pred[a] + ratio * (vs[a] - n.v[a] - g.l4 * dt * n.a[a]);
    }
    // The prescribed components from wf, the free ones from the prediction.
    Real t[3] = {x[0] - wf[0], x[1] - wf[1], x[2] - wf[2]};
    project(fix, &w.normal[3 * d], t);
    for (int a = 0; a < 3; ++a) x[a] = wf[a] + t[a];
  }
  // Ghost unknowns: the solve must see the velocities the ghosts will hold after apply_boundaries,
  // the mirror images sign * w_image, not a wall value (which the transfers back would then contradict).
  w.ghost_dof.clear();
  w.ghost_image.clear();
  w.ghost_sign.clear();
  if (!state.ghosts_.empty())
    for (int64_t d = 0; d < nd; ++d) {  // serial: few, and two ghosts may share an image
      const uint32_t gi = state.ghost_of_[w.node_of[d]];
      if (!gi) continue;
      const Ghost& gh = state.ghosts_[gi - 1];
      w.ghost_dof.push_back(int32_t(d));
      w.ghost_image.push_back(state.nodes_[gh.mirror].m > 0 ? w.dof_of[gh.mirror] : -1);
      for (int a = 0; a < 3; ++a) w.ghost_sign.push_back(gh.sign[a]);
    }
  // Right-hand side c_m m v~ + m (g - a) - sum_p V s0 grad w, and the preconditioner's blocks
  // c_m m I + sum_p V (mu |grad w|^2 I + (mu + bulk) grad w grad w^T).
  std::vector<Real>& blk = w.block;
  blk.assign(6 * nd, 0);
  const bool multigrid = state.params.linear_preconditioner == kPrecondMultigrid;
  if (multigrid) w.viscosity.assign(2 * nd, 0);
  state.for_each_block_colored([&](uint32_t p) {
    const Stencil s = state.transfer_stencil(p);
    const Real V = w.vol[p], mu = w.mu[p], lam = w.bulk[p];
    const Real* s0 = &w.s0[6 * p];
    const Real S[3][3] = {{s0[0], s0[3], s0[4]}, {s0[3], s0[1], s0[5]}, {s0[4], s0[5], s0[2]}};
    for_each_unknown_of_stencil(s, [&](int32_t d, const Real* gw, Real N) {
      for (int r = 0; r < 3; ++r) w.rhs[3 * d + r] -= V * (S[r][0] * gw[0] + S[r][1] * gw[1] + S[r][2] * gw[2]);
      const Real g2 = gw[0] * gw[0] + gw[1] * gw[1] + gw[2] * gw[2], ml = V * (mu + lam);
      Real* B = &blk[6 * d];
      B[0] += V * mu * g2 + ml * gw[0] * gw[0];
      B[1] += V * mu * g2 + ml * gw[1] * gw[1];
      B[2] += V * mu * g2 + ml * gw[2] * gw[2];
      B[3] += ml * gw[0] * gw[1];
      B[4] += ml * gw[0] * gw[2];
      B[5] += ml * gw[1] * gw[2];
      if (multigrid) {
        w.viscosity[2 * d] += N * V * mu;
        w.viscosity[2 * d + 1] += N * ml;
      }
    });
  });
  const bool block_jacobi = state.params.linear_preconditioner != kPrecondJacobi;  // multigrid adds to block Jacobi
  // The coarse correction pays only where the viscous part of the operator outweighs its mass term
  // (docs/derivations.md, "Multigrid preconditioner"): their diagonals' ratio decides, per step.
  w.multigrid_active = false;
  if (multigrid) {
    Real viscous = 0, mass = 0;
    for (int64_t d = 0; d < nd; ++d) {  // serial: the same decision for any thread count
      viscous += blk[6 * d] + blk[6 * d + 1] + blk[6 * d + 2];
      mass += 3 * w.mass[d];
    }
    w.multigrid_active = viscous > kMultigridStiffness * mass;
  }
#pragma omp parallel for schedule(static)
  for (int64_t d = 0; d < nd; ++d) {
    const Node& n = state.nodes_[w.node_of[d]];
    for (int a = 0; a < 3; ++a) w.rhs[3 * d + a] += w.mass[d] * n.v_pred[a] + n.m * (state.params.gravity[a] - n.a[a]);
    Real* B = &blk[6 * d];
    B[0] += w.mass[d];
    B[1] += w.mass[d];
    B[2] += w.mass[d];
  }
  // The diagonal block of E^T A E at an image gains its ghosts' blocks (with their signs).
  static constexpr int kRow[6] = {0, 1, 2, 0, 0, 1}, kCol[6] = {0, 1, 2, 1, 2, 2};
  for (size_t k = 0; k < w.ghost_dof.size(); ++k) {
    const int32_t im = w.ghost_image[k];
    if (im < 0) continue;
    const Real* s = &w.ghost_sign[3 * k];
    const Real* Bg = &blk[6 * w.ghost_dof[k]];
    for (int e = 0; e < 6; ++e) blk[6 * im + e] += s[kRow[e]] * s[kCol[e]] * Bg[e];
  }
#pragma omp parallel for schedule(static)
  for (int64_t d = 0; d < nd; ++d) {
    Real* B = &blk[6 * d];
    if (!block_jacobi) B[3] = B[4] = B[5] = 0;
    if (w.fix[d] == 2) {
      const Real I[6] = {1, 1, 1, 0, 0, 0};
      std::copy(I, I + 6, B);
      continue;
    }
    if (w.fix[d] == 1 || w.fix[d] == 3) {  // P B P + I - P: the block of the constrained operator
      const Real* nv = &w.normal[3 * d];
      Real M[3][3] = {{B[0], B[3], B[4]}, {B[3], B[1], B[5]}, {B[4], B[5], B[2]}}, Pm[3][3], PM[3][3], Q[3][3];
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) Pm[r][c] = w.fix[d] == 1 ? (r == c) - nv[r] * nv[c] : nv[r] * nv[c];
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) {
          PM[r][c] = 0;
          for (int k = 0; k < 3; ++k) PM[r][c] += Pm[r][k] * M[k][c];
        }
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) {
          Q[r][c] = (r == c) - Pm[r][c];
          for (int k = 0; k < 3; ++k) Q[r][c] += PM[r][k] * Pm[k][c];
        }
      const Real sym[6] = {Q[0][0], Q[1][1], Q[2][2], Q[0][1], Q[0][2], Q[1][2]};
      std::copy(sym, sym + 6, B);
      if (!block_jacobi) B[3] = B[4] = B[5] = 0;
    }
    Real inv[6];
    invert_sym3(B, inv);
    std::copy(inv, inv + 6, B);
  }
  for (size_t k = 0; k < w.ghost_dof.size(); ++k) {  // the mirrored components are identity rows
    Real* B = &blk[6 * w.ghost_dof[k]];
    for (int a = 0; a < 3; ++a)
      if (w.ghost_sign[3 * k + a] != 0) B[a] = 1;
    B[3] = B[4] = B[5] = 0;
  }
  if (w.multigrid_active) implicit_multigrid_setup();
}

void MpmState::lattice_box(const std::vector<uint32_t>& nodes, LatticeBox& box, std::vector<int64_t>& box_of,
                         int step) const {
  const auto coords = [&](size_t node, int* c) {
    c[0] = int(node / (size_t(n_[1]) * n_[2])) / step;
    c[1] = int((node / n_[2]) % n_[1]) / step;
    c[2] = int(node % n_[2]) / step;
  };
  int lo[3] = {n_[0], n_[1], n_[2]}, hi[3] = {-1, -1, -1};
  int c[3];
  for (const uint32_t node : nodes) {
    coords(node, c);
    for (int a = 0; a < 3; ++a) {
      lo[a] = std::min(lo[a], c[a]);
      hi[a] = std::max(hi[a], c[a]);
    }
  }
  for (int a = 0; a < 3; ++a) {
    box.lo[a] = nodes.empty() ? 0 : lo[a] - 1;
    box.n[a] = nodes.empty() ? 1 : hi[a] - lo[a] + 3;
  }
  box_of.resize(nodes.size());
  for (size_t d = 0; d < nodes.size(); ++d) {
    coords(nodes[d], c);
    box_of[d] = int64_t(box.index(c));
  }
}

// The velocity solve's multigrid: for each component a, the diagonal blocks of the viscous operator,
// -div(mu grad u_a) - d_a((mu + bulk) d_a u_a), as 7-point operators on the unknowns' nodes plus the mass
// term c_m m (the coupling between components is left out). Face weights: the mean of the two nodes'
// sum_p N V mu (and N V (mu + bulk) along a) over dx^2. A component fixed by its constraint (sticky,
// or a slip normal along the axis) or mirrored antisymmetrically by a ghost is Dirichlet, its faces'
// weights on its neighbours' diagonal (diag0: the coarsening keeps such a term, lumped, where Dirichlet
// nodes would make every coarse node over them Dirichlet, GridMultigrid::build); a component
// mirrored symmetrically, and every node without mass (the free surface), is a Neumann boundary.
void SemiImplicitStepper::implicit_multigrid_setup() {
  ImplicitWork& w = implicit_;
  const int64_t nd = int64_t(w.node_of.size());
  state.lattice_box(w.node_of, w.box, w.box_of);
  const size_t nb = w.box.size();
  // 0: inactive, 1: free, 2: Dirichlet, per unknown and component
  std::vector<uint8_t> kind(3 * nd, 1);
  const Real tight = Real(1e-9);
#pragma omp parallel for schedule(static)
  for (int64_t d = 0; d < nd; ++d) {
    const Real* n = &w.normal[3 * d];
    for (int a = 0; a < 3; ++a) {
      const uint8_t f = w.fix[d];
      if (f == 2 || (f == 1 && std::abs(n[a]) > 1 - tight) || (f == 3 && std::abs(n[a]) < tight)) kind[3 * d + a] = 2;
    }
  }
  for (size_t k = 0; k < w.ghost_dof.size(); ++k)
    for (int a = 0; a < 3; ++a) {
      const Real sign = w.ghost_sign[3 * k + a];
      if (sign != 0) kind[3 * w.ghost_dof[k] + a] = sign > 0 && w.ghost_image[k] >= 0 ? 0 : 2;
    }
  const Real inv_dx2 = state.inv_dx_ * state.inv_dx_;
  const int64_t stride[3] = {int64_t(state.n_[1]) * state.n_[2], state.n_[2], 1};
  for (int a = 0; a < 3; ++a) {
    MgLevel& L = w.mg[a].fine();
    L.reset(w.box.n);
#pragma omp parallel for schedule(static)
    for (int64_t d = 0; d < nd; ++d) {  // each free node: its faces towards +e_dir, its Dirichlet faces
      const int64_t b = w.box_of[d];
      if (kind[3 * d + a] != 1) continue;
      L.active[b] = L.free[b] = 1;
      L.diag0[b] = w.mass[d];
      const size_t node = w.node_of[d];
      const int c[3] = {int(node / (size_t(state.n_[1]) * state.n_[2])), int((node / state.n_[2]) % state.n_[1]), int(node % state.n_[2])};
      for (int dir = 0; dir < 3; ++dir)
        for (int side = -1; side <= 1; side += 2) {
          if (c[dir] + side < 0 || c[dir] + side >= state.n_[dir]) continue;
          const int32_t e = w.dof_of[int64_t(node) + side * stride[dir]];
          if (e < 0 || !kind[3 * e + a]) continue;
          const Real* vd = &w.viscosity[2 * d];
          const Real* ve = &w.viscosity[2 * e];
          const Real kd = vd[0] + (dir == a ? vd[1] : Real(0)), ke = ve[0] + (dir == a ? ve[1] : Real(0));
          const Real weight = Real(0.5) * (kd + ke) * inv_dx2;
          if (kind[3 * e + a] == 2) L.diag0[b] += weight;
          else if (side > 0) L.w[3 * size_t(b) + dir] = weight;
        }
    }
    GridMultigrid::assemble_diagonal(L);
    w.mg[a].build();
  }
  w.box_r.assign(nb, 0);
  w.box_z.assign(nb, 0);
}

// u_ghost = sign u_image on the mirrored components (the map E from the independent unknowns).
void SemiImplicitStepper::mirror_ghosts(std::vector<Real>& u) const {
  const ImplicitWork& w = implicit_;
  for (size_t k = 0; k < w.ghost_dof.size(); ++k) {
    const int32_t g = w.ghost_dof[k], im = w.ghost_image[k];
    for (int a = 0; a < 3; ++a) {
      const Real s = w.ghost_sign[3 * k + a];
      if (s != 0) u[3 * g + a] = im >= 0 ? s * u[3 * im + a] : Real(0);
    }
  }
}

// E^T: a mirrored component's residual (force) belongs to its image; the ghost's row is left zero.
void SemiImplicitStepper::fold_ghosts(std::vector<Real>& y) const {
  const ImplicitWork& w = implicit_;
  for (size_t k = 0; k < w.ghost_dof.size(); ++k) {
    const int32_t g = w.ghost_dof[k], im = w.ghost_image[k];
    for (int a = 0; a < 3; ++a) {
      const Real s = w.ghost_sign[3 * k + a];
      if (s == 0) continue;
      if (im >= 0) y[3 * im + a] += s * y[3 * g + a];
      y[3 * g + a] = 0;
    }
  }
}

// y = (c_m M + K) u: for each particle D(u) at its transfer position, then V (2 mu D + bulk tr D I) grad w.
void SemiImplicitStepper::implicit_apply(const std::vector<Real>& u, std::vector<Real>& y) {
  ImplicitWork& w = implicit_;
  const int64_t nd = int64_t(w.node_of.size());
#pragma omp parallel for schedule(static)
  for (int64_t d = 0; d < nd; ++d)
    for (int a = 0; a < 3; ++a) y[3 * d + a] = w.mass[d] * u[3 * d + a];
  // Velocity gradient and stress by columns in 4-lane registers (the row index in the lanes), as the
  // transfers' sums: a third of the scalar multiply-adds of the gather and of the scatter.
  state.for_each_block_colored([&](uint32_t p) {
    const Stencil s = state.transfer_stencil(p);
    int32_t dofs[27];
    Real gws[27][3];
    Lanes L_col[3] = {};
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j)
        for (int k = 0; k < 3; ++k) {
          const int e = 9 * i + 3 * j + k;
          const int32_t d = w.dof_of[state.node_index(s.base[0] + i, s.base[1] + j, s.base[2] + k)];
          dofs[e] = d;
          Real* gw = gws[e];
          gw[0] = s.dw[0][i] * s.w[1][j] * s.w[2][k];
          gw[1] = s.w[0][i] * s.dw[1][j] * s.w[2][k];
          gw[2] = s.w[0][i] * s.w[1][j] * s.dw[2][k];
          if (d < 0) continue;
          const Lanes ud = {u[3 * d], u[3 * d + 1], u[3 * d + 2], Real(0)};
          for (int c = 0; c < 3; ++c) L_col[c] += ud * gw[c];
        }
    const Real V = w.vol[p], mu = w.mu[p], div = L_col[0][0] + L_col[1][1] + L_col[2][2];
    Lanes S_col[3];
    const Real bulk_div = w.bulk[p] * div;
    for (int c = 0; c < 3; ++c) {
      const Lanes row_c = {L_col[0][c], L_col[1][c], L_col[2][c], Real(0)};  // row c of L: column c of L^T
      const Lanes diagonal = {c == 0 ? bulk_div : Real(0), c == 1 ? bulk_div : Real(0), c == 2 ? bulk_div : Real(0),
                              Real(0)};
      S_col[c] = V * (mu * (L_col[c] + row_c) + diagonal);
    }
    for (int e = 0; e < 27; ++e) {
      const int32_t d = dofs[e];
      if (d < 0) continue;
      const Real* gw = gws[e];
      const Lanes f = S_col[0] * gw[0] + S_col[1] * gw[1] + S_col[2] * gw[2];
      for (int r = 0; r < 3; ++r) y[3 * d + r] += f[r];
    }
  });
}

// The lumped nodal system evaluates the force at w = v~_i + W2L5 dt (abar_i - a_i) / W1L6, but the
// particles then move by their own increments (G2P(abar) - a_p) / W1L6, whose P2G is
// (S abar - a_i) / W1L6 with the smoothing S = P2G G2P = M^-1 M_consistent. The difference,
// W2L5 dt (I - S) abar / W1L6, is O(dt) and makes the schemes first order in dt at a fixed grid
// (docs/derivations.md, "Implicit schemes"). out = M (S - I) abar, the right-hand side's correction.
void SemiImplicitStepper::implicit_smoothing_defect(const std::vector<Real>& abar, std::vector<Real>& out) {
  ImplicitWork& w = implicit_;
  const int64_t nd = int64_t(w.node_of.size());
  out.assign(3 * nd, 0);
  state.for_each_block_colored([&](uint32_t p) {
    const Stencil s = state.transfer_stencil(p);
    Real u[3] = {0, 0, 0};
    int32_t dofs[27];
    Real ws[27];
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j)
        for (int k = 0; k < 3; ++k) {
          const int e = 9 * i + 3 * j + k;
          dofs[e] = w.dof_of[state.node_index(s.base[0] + i, s.base[1] + j, s.base[2] + k)];
          ws[e] = s.w[0][i] * s.w[1][j] * s.w[2][k];
          if (dofs[e] >= 0)
            for (int a = 0; a < 3; ++a) u[a] += ws[e] * abar[3 * dofs[e] + a];
        }
    const Real m = state.particles.mass[p];
    for (int e = 0; e < 27; ++e)
      if (dofs[e] >= 0)
        for (int a = 0; a < 3; ++a) out[3 * dofs[e] + a] += ws[e] * m * u[a];
  });
#pragma omp parallel for schedule(static)
  for (int64_t d = 0; d < nd; ++d) {
    const Real m = state.nodes_[w.node_of[d]].m;
    for (int a = 0; a < 3; ++a) out[3 * d + a] -= m * abar[3 * d + a];
  }
}

// ---- phase: after the solve, abar on the nodes; stresses, density and outputs on the particles --
void SemiImplicitStepper::implicit_finish(Real dt) {
  implicit_particles_finish(dt, false);
  implicit_node_accelerations(dt);
}

// sigma_NL, rho and the outputs from the algorithmic velocity w = implicit_.x on the unknowns (the
// partitioned step calls it after its pressure solve, with w corrected: pressure_finish). Incompressible
// (the partitioned scheme): the density is not integrated and the polymer sees the isochoric part of
// grad w, as in implicit_coefficients.
void SemiImplicitStepper::implicit_particles_finish(Real dt, bool incompressible) {
  ImplicitWork& w = implicit_;
  const Gs4First& gs = state.params.stress;
  const size_t np = state.particles.size();
  const bool density_from_J = state.params.density_mode == kDensityFromJ;
  const Real s_gain = gs.W2L5 * dt;
#pragma omp parallel for schedule(static)
  for (int64_t p = 0; p < int64_t(np); ++p) {
    const Stencil s = state.transfer_stencil(p);
    Mat3 L = zero3();
    for_each_unknown_of_stencil(s, [&](int32_t d, const Real* gw, Real) {
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) L(r, c) += w.x[3 * d + r] * gw[c];
    });
    const Sym3 D = sym_part(L);
    const Real div = trace(D);
    if (!density_from_J && !incompressible)
      continuity_update(gs, state.particles.density[p], state.particles.density_rate[p], div, dt);
    state.particles.pressure[p] = w.p0[p] - w.bulk[p] * div;
    Sym3 snl_alg = zero_sym();
    if (w.ds_gain[p] != 0) {
      Sym3 sn, rn, ds;
      for (int q = 0; q < 6; ++q) {
        sn.s[q] = state.particles.sigma_nl[6 * p + q];
        rn.s[q] = state.particles.sigma_nl_rate[6 * p + q];
        ds.s[q] = w.ds0[6 * p + q];
      }
      ds = ds + w.ds_gain[p] * (incompressible ? sym_part(isochoric_part(L)) : D);
      snl_alg = gs4_predict(gs, sn, rn, dt) + s_gain * ds;
      gs4_update(gs, sn, rn, ds, dt);
      for (int q = 0; q < 6; ++q) {
        state.particles.sigma_nl[6 * p + q] = sn.s[q];
        state.particles.sigma_nl_rate[6 * p + q] = rn.s[q];
      }
    }
    // The local viscous stress of w (the solid's deviatoric stress is explicit, in s0).
    const bool solid = w.solid[p];
    Sym3 sl;
    if (solid) {
      for (int q = 0; q < 6; ++q) sl.s[q] = w.s0[6 * p + q] + (q < 3 ? w.p0[p] : Real(0));
    } else {
      sl = (2 * w.mu_local[p]) * D;
    }
    for (int q = 0; q < 6; ++q) state.particles.sigma_l[6 * p + q] = sl.s[q];
    if (state.heat_ && state.params.viscous_heating) state.viscous_power_[p] = solid ? Real(0) : w.vol[p] * ddot(sl + snl_alg, D);
  }
}

void SemiImplicitStepper::implicit_node_accelerations(Real dt) {
  const ImplicitWork& w = implicit_;
  const Gs4Second& g = state.params.dynamics;
  const int64_t nd = int64_t(w.node_of.size());
  const Real inv = g.W1L6 / (g.W2L5 * dt);
#pragma omp parallel for schedule(static)
  for (int64_t d = 0; d < nd; ++d) {
    // abar = g + F(w) / m: the correction moved w only, it is not a force.
    Node& n = state.nodes_[w.node_of[d]];
    Real abar[3];
    for (int a = 0; a < 3; ++a) abar[a] = solved_acceleration(n, d, a, inv);
    for (int a = 0; a < 3; ++a) n.abar[a] = abar[a];
  }
}

void SemiImplicitStepper::implicit_stress_and_force(Real dt, StepReport& report) {
  static const size_t stress_phase =
      size_t(std::find(state.phase_names().begin(), state.phase_names().end(), "stress") - state.phase_names().begin());
  ScopedSeconds timer(state.phase_seconds_[stress_phase]);
  if (!implicit_coefficients(dt, true, report)) return;
  if (!implicit_contact_solve(dt, report)) return;
  implicit_contact_friction(dt);
  implicit_finish(dt);
}

// Coulomb friction on a separate contact limits the tangential velocity change by friction times the normal
// one. The explicit step's abar = g + f/m moves a resting node into the contact, and apply_boundaries takes
// the normal velocity out again and the tangential by friction times it. A contact the solve prescribes is
// met by w already: its abar = g + (f + R)/m holds the contact's reaction R, apply_boundaries found no
// normal velocity to take out, and the contact had no friction at all (docs/derivations.md, "Friction of the
// contacts the solve prescribes"). Here R = (I - P)(A w - b) on the frictional unknowns, and where it
// pushes the liquid off every separate contact of the node (a pulling one is not released: the solve's
// stresses held it), the node's new velocity without R goes through apply_boundaries' rule
// (constrain_contacts) and w takes the result, so that the density, sigma_NL and abar of implicit_finish
// follow the velocity the particles get.
void SemiImplicitStepper::implicit_contact_friction(Real dt) {
  ImplicitWork& w = implicit_;
  if (std::none_of(w.frictional.begin(), w.frictional.end(), [](uint8_t f) { return f != 0; })) return;
  const Gs4Second& g = state.params.dynamics;
  const int64_t nd = int64_t(w.node_of.size());
  const Real inv = g.W1L6 / (g.W2L5 * dt), k = g.l5 * dt / g.W1L6, w_per_v = g.W2L5 / g.l5;
  implicit_apply(w.x, w.ax);  // w.x holds the ghosts' mirror values (implicit_velocity_solve)
  fold_ghosts(w.ax);
#pragma omp parallel for schedule(static)
  for (int64_t d = 0; d < nd; ++d) {
    if (!w.frictional[d]) continue;
    Real r[3], rc[3];
    for (int a = 0; a < 3; ++a) r[a] = rc[a] = w.ax[3 * d + a] - w.b[3 * d + a];
    project(w.fix[d], &w.normal[3 * d], r);  // the free part, zero after the solve but for its tolerance
    for (int a = 0; a < 3; ++a) rc[a] -= r[a];
    const auto along = [&](const Real* n) { return rc[0] * n[0] + rc[1] * n[1] + rc[2] * n[2]; };
    const Real tol = Real(1e-9) * std::sqrt(along(rc));
    const size_t i = w.node_of[d];
    const int c = state.colliders_.empty() ? 0 : state.collider_of_[i];
    bool pushes = along(rc) > 0;
    if (c) {
      pushes = pushes && along(&w.normal[3 * d]) > 0;  // fix 1: the collider's normal
    } else {
      const uint16_t set = state.wall_set_of_[i];
      for (uint32_t q = state.wall_set_start_[set]; q < state.wall_set_start_[set + 1] && pushes; ++q) {
        const Boundary& wall = state.boundaries_[state.wall_set_walls_[q]];
        pushes = wall.type != kContactSeparate || along(wall.normal) >= -tol;
      }
    }
    if (!pushes) continue;
    const Node& n = state.nodes_[i];
    Real v1[3], v0[3];
    for (int a = 0; a < 3; ++a) {
      v1[a] = n.v[a] + g.l4 * dt * n.a[a] + g.l5 * dt * gs4_acceleration_increment(g, solved_acceleration(n, d, a, inv), n.a[a]);
      v0[a] = v1[a] - k * rc[a] / n.m;
    }
    state.constrain_contacts(i, v0);
    for (int a = 0; a < 3; ++a) w.x[3 * d + a] += w_per_v * (v0[a] - v1[a]);
  }
  mirror_ghosts(w.x);
}

// The velocity solve, and again with the separate contacts its v^{n+1} enters held (implicit_hold_contacts).
// The constraints stay in implicit_.fix for what follows (the partitioned scheme's pressure solve).
bool SemiImplicitStepper::implicit_contact_solve(Real dt, StepReport& report) {
  bool solved = implicit_velocity_solve(dt, report);
  if (solved && implicit_hold_contacts(dt)) {
    const auto first_iterations = report.linear_iterations;
    solved = implicit_velocity_solve(dt, report);
    report.linear_iterations += first_iterations;  // the report counts both passes' CG iterations
  }
  implicit_.held.clear();
  return solved;
}

// A separate contact the solve left free (v~ did not close on it) but whose new velocity
// v^{n+1} = v + l4 dt a + l5 dt da moves into it would be clipped by apply_boundaries from v^{n+1}
// only, not from the density and stresses the solve integrated with w: resting on a separate floor,
// v~.n ~ 0 flips sign step to step, and the particles on it lose det F every other step (the bunny
// melting scenes: min J 0.15 in 0.3 s; docs/derivations.md, "Separate contacts in the implicit solve").
// Such contacts are held closed and the system solved again (true: some were).
bool SemiImplicitStepper::implicit_hold_contacts(Real dt) {
  ImplicitWork& w = implicit_;
  const Gs4Second& g = state.params.dynamics;
  const int64_t nd = int64_t(w.node_of.size());
  const Real inv = g.W1L6 / (g.W2L5 * dt);
  w.held.assign(nd, 0);
  int64_t count = 0;
#pragma omp parallel for schedule(static) reduction(+ : count)
  for (int64_t d = 0; d < nd; ++d) {
    const size_t i = w.node_of[d];
    if (state.ghost_of_[i] || w.fix[d] != 0) continue;  // prescribed already (a corner's free separate wall is left)
    const int b = state.constrained_[i];
    const int c = state.colliders_.empty() ? 0 : state.collider_of_[i];
    if (!b && !c) continue;
    const Node& n = state.nodes_[i];
    Real v1[3];
    for (int a = 0; a < 3; ++a) {
      const Real abar = solved_acceleration(n, d, a, inv);
      v1[a] = n.v[a] + g.l4 * dt * n.a[a] + g.l5 * dt * gs4_acceleration_increment(g, abar, n.a[a]);
    }
    const auto enters = [&](const Real* nv, const Real* vs) {
      return (v1[0] - vs[0]) * nv[0] + (v1[1] - vs[1]) * nv[1] + (v1[2] - vs[2]) * nv[2] < 0;
    };
    bool hold = false;
    if (c) {
      const Collider& col = state.colliders_[c - 1];
      if (col.type == kContactSeparate) {
        const Real xi[3] = {state.node_position(i, 0), state.node_position(i, 1), state.node_position(i, 2)};
        Real normal[3], vs[3];
        col.sdf(xi, Real(0.5) * state.grid_.dx, normal);
        col.velocity_at(xi, vs);
        hold = enters(normal, vs);
      }
    } else {
      const Real still[3] = {0, 0, 0};
      const uint16_t set = state.wall_set_of_[i];
      for (uint32_t q = state.wall_set_start_[set]; q < state.wall_set_start_[set + 1] && !hold; ++q) {
        const Boundary& wall = state.boundaries_[state.wall_set_walls_[q]];
        hold = wall.type == kContactSeparate && enters(wall.normal, still);
      }
    }
    w.held[d] = hold;
    count += hold;
  }
  if (count == 0) w.held.clear();
  return count > 0;
}

// ---- phase: the unknowns and the two PCG solves for w (false, with report filled, on failure) ----
bool SemiImplicitStepper::implicit_velocity_solve(Real dt, StepReport& report) {
  implicit_unknowns(dt);
  ImplicitWork& w = implicit_;
  const int64_t nd = int64_t(w.node_of.size());
  w.tmp.resize(3 * nd);
  w.ax.resize(3 * nd);
  // The constrained system: free components (P) carry the equations, prescribed ones identity rows:
  //   (P A P + I - P) x = P (b - A x_c) + x_c,  x_c = (I - P) x0 with the prescribed values.
  const auto constrained_apply = [&](const std::vector<Real>& u, std::vector<Real>& y) {
#pragma omp parallel for schedule(static)
    for (int64_t d = 0; d < nd; ++d) {
      for (int a = 0; a < 3; ++a) w.tmp[3 * d + a] = u[3 * d + a];
      project(w.fix[d], &w.normal[3 * d], &w.tmp[3 * d]);
    }
    mirror_ghosts(w.tmp);
    implicit_apply(w.tmp, y);
    fold_ghosts(y);
#pragma omp parallel for schedule(static)
    for (int64_t d = 0; d < nd; ++d) {
      Real* yd = &y[3 * d];
      project(w.fix[d], &w.normal[3 * d], yd);
      for (int a = 0; a < 3; ++a) yd[a] += u[3 * d + a] - w.tmp[3 * d + a];
    }
    for (size_t k = 0; k < w.ghost_dof.size(); ++k)  // identity rows (tmp held the mirror there)
      for (int a = 0; a < 3; ++a)
        if (w.ghost_sign[3 * k + a] != 0) y[3 * w.ghost_dof[k] + a] = u[3 * w.ghost_dof[k] + a];
  };
  // x_c and the right-hand side's correction.
  std::vector<Real>& xc = w.xc;
  xc.assign(3 * nd, 0);
#pragma omp parallel for schedule(static)
  for (int64_t d = 0; d < nd; ++d) {
    Real t[3] = {w.x[3 * d], w.x[3 * d + 1], w.x[3 * d + 2]};
    project(w.fix[d], &w.normal[3 * d], t);
    for (int a = 0; a < 3; ++a) xc[3 * d + a] = w.x[3 * d + a] - t[a];
  }
  // b before the constraints enter it: the contacts' reactions are A w - b on their components.
  const bool reactions = std::any_of(w.frictional.begin(), w.frictional.end(), [](uint8_t f) { return f != 0; });
  if (reactions) {
    w.b = w.rhs;
    fold_ghosts(w.b);
  }
  mirror_ghosts(w.x);
  mirror_ghosts(xc);  // a ghost of a prescribed component is prescribed too: E x_c
  implicit_apply(xc, w.ax);
  for (size_t k = 0; k < w.ghost_dof.size(); ++k)  // x_c holds only the images' prescribed values
    for (int a = 0; a < 3; ++a)
      if (w.ghost_sign[3 * k + a] != 0) xc[3 * w.ghost_dof[k] + a] = 0;
#pragma omp parallel for schedule(static)
  for (int64_t d = 0; d < nd; ++d)
    for (int a = 0; a < 3; ++a) w.rhs[3 * d + a] -= w.ax[3 * d + a];
  fold_ghosts(w.rhs);
#pragma omp parallel for schedule(static)
  for (int64_t d = 0; d < nd; ++d) {
    Real* b = &w.rhs[3 * d];
    project(w.fix[d], &w.normal[3 * d], b);
    for (int a = 0; a < 3; ++a) b[a] += xc[3 * d + a];
  }
  for (size_t k = 0; k < w.ghost_dof.size(); ++k)  // identity rows: the start value, solved for exactly
    for (int a = 0; a < 3; ++a)
      if (w.ghost_sign[3 * k + a] != 0) w.rhs[3 * w.ghost_dof[k] + a] = w.x[3 * w.ghost_dof[k] + a];
  // Multigrid, two-level additive: z = P (B^-1 + C) P r + (I - P) r with B the 3x3 blocks (block Jacobi),
  // C the components' coarse-grid corrections (GridMultigrid::add_coarse_correction) and P the projection
  // onto the free components (the ghosts' mirrored ones are identity rows): symmetric positive definite.
  const auto block_jacobi = [&](int64_t d, const Real* rd, Real* zd) {  // zd = B_d rd
    const Real* B = &w.block[6 * d];
    zd[0] = B[0] * rd[0] + B[3] * rd[1] + B[4] * rd[2];
    zd[1] = B[3] * rd[0] + B[1] * rd[1] + B[5] * rd[2];
    zd[2] = B[4] * rd[0] + B[5] * rd[1] + B[2] * rd[2];
  };
  const bool multigrid = w.multigrid_active;
  if (multigrid) w.mg_z.resize(3 * nd);
  const auto multigrid_precondition = [&](const std::vector<Real>& r, std::vector<Real>& z) {
#pragma omp parallel for schedule(static)
    for (int64_t d = 0; d < nd; ++d) {
      for (int a = 0; a < 3; ++a) z[3 * d + a] = r[3 * d + a];
      project(w.fix[d], &w.normal[3 * d], &z[3 * d]);
    }
    for (size_t k = 0; k < w.ghost_dof.size(); ++k)
      for (int a = 0; a < 3; ++a)
        if (w.ghost_sign[3 * k + a] != 0) z[3 * w.ghost_dof[k] + a] = 0;
    for (int a = 0; a < 3; ++a) {
      const MgLevel& L = w.mg[a].fine();
#pragma omp parallel for schedule(static)
      for (int64_t d = 0; d < nd; ++d) {
        w.box_r[w.box_of[d]] = L.free[w.box_of[d]] ? z[3 * d + a] : Real(0);
        w.box_z[w.box_of[d]] = 0;
      }
      w.mg[a].add_coarse_correction(w.box_r, w.box_z);
#pragma omp parallel for schedule(static)
      for (int64_t d = 0; d < nd; ++d) w.mg_z[3 * d + a] = L.free[w.box_of[d]] ? w.box_z[w.box_of[d]] : Real(0);
    }
#pragma omp parallel for schedule(static)
    for (int64_t d = 0; d < nd; ++d) {
      Real* zd = &z[3 * d];
      const Real* rd = &r[3 * d];
      Real* g = &w.mg_z[3 * d];
      Real jac[3];
      block_jacobi(d, zd, jac);  // of P r
      for (int a = 0; a < 3; ++a) g[a] += jac[a];
      project(w.fix[d], &w.normal[3 * d], g);
      for (int a = 0; a < 3; ++a) zd[a] = g[a] + rd[a] - zd[a];  // z held P r
    }
    for (size_t k = 0; k < w.ghost_dof.size(); ++k)
      for (int a = 0; a < 3; ++a)
        if (w.ghost_sign[3 * k + a] != 0) z[3 * w.ghost_dof[k] + a] = r[3 * w.ghost_dof[k] + a];
  };
  const auto precondition = [&](const std::vector<Real>& r, std::vector<Real>& z) {
    if (multigrid) {
      multigrid_precondition(r, z);
      return;
    }
#pragma omp parallel for schedule(static)
    for (int64_t d = 0; d < nd; ++d) block_jacobi(d, &r[3 * d], &z[3 * d]);
  };
  const Real bnorm = std::sqrt(deterministic_dot(w.rhs, w.rhs, w.krylov.partial));
  const auto fail = [&](const KrylovInfo& info) {
    report.ok = false;
    report.quantity = "v (the implicit velocity solve did not converge: " + std::to_string(info.iterations) +
                      " iterations, relative residual " + std::to_string(info.residual) +
                      "; raise solver.linear_max_iterations or lower the step)";
  };
  // Solve 1, the lumped system. Its accelerations abar0 = a + c_m (w0 - v~) are bounded by the
  // implicit solve (unlike an explicit estimate, whose stiff part (S - I) would amplify at free
  // surfaces), so the defect M (S - I) abar0 is a safe correction: solve 2 from w0 leaves an O(dt^2)
  // inconsistency in w, enough for second order.
  const DenseSpace unknowns{3 * nd, w.krylov.partial};
  const KrylovInfo first = pcg(unknowns, constrained_apply, precondition, w.rhs, w.x,
                               {state.params.linear_tol, state.params.linear_max_iter, Real(1e-13) * bnorm}, w.krylov);
  report.linear_iterations = first.iterations;
  report.linear_residual = first.residual;
  if (!first.converged) {
    fail(first);
    return false;
  }
  mirror_ghosts(w.x);
  // APIC hands the nodal v^{n+1} back through (v_p, C_p), not through G2P(abar) increments, so the
  // lumped system is already what its particles carry: the defect would be an explicit force
  // -M (I - S) abar0, of the size of abar0 itself for the grid's rough modes (S ~ 0 there), and it
  // made the droplet blow up (docs/derivations.md, "The consistent-mass defect and APIC").
  if (state.params.transfer == kTransferApic) {
    w.correction.assign(3 * nd, 0);
    bool finite = true;
    for (int64_t e = 0; e < 3 * nd && finite; ++e) finite = std::isfinite(w.x[e]);
    if (!finite) {
      fail(first);
      return false;
    }
    return true;
  }
  const Real c_m = state.params.dynamics.W1L6 / (state.params.dynamics.W2L5 * dt);
#pragma omp parallel for schedule(static)
  for (int64_t d = 0; d < nd; ++d) {
    const Node& n = state.nodes_[w.node_of[d]];
    for (int a = 0; a < 3; ++a) w.ax[3 * d + a] = n.a[a] + c_m * (w.x[3 * d + a] - n.v_pred[a]);
  }
  implicit_smoothing_defect(w.ax, w.correction);
  w.tmp = w.correction;  // the nodes' own defects stay in w.correction (implicit_finish takes them out)
  fold_ghosts(w.tmp);
  if (reactions)
    for (int64_t e = 0; e < 3 * nd; ++e) w.b[e] += w.tmp[e];
#pragma omp parallel for schedule(static)
  for (int64_t d = 0; d < nd; ++d) {
    Real c[3] = {w.tmp[3 * d], w.tmp[3 * d + 1], w.tmp[3 * d + 2]};
    project(w.fix[d], &w.normal[3 * d], c);
    for (int a = 0; a < 3; ++a) w.rhs[3 * d + a] += c[a];
  }
  // Converged to the first solve's absolute tolerance: the correction is small, so this is cheap.
  const Real second_floor = std::max(state.params.linear_tol * first.initial, Real(1e-13) * bnorm);
  const KrylovInfo second = pcg(unknowns, constrained_apply, precondition, w.rhs, w.x,
                                {Real(0), state.params.linear_max_iter, second_floor}, w.krylov);
  report.linear_iterations += second.iterations;
  // Relative to solve 1's initial residual; a solve 2 that had nothing to do ends at its initial residual.
  const Real final_residual = second.iterations > 0 ? second.initial * second.residual : second.initial;
  report.linear_residual = first.initial > 0 ? final_residual / first.initial : Real(0);
  mirror_ghosts(w.x);
  bool finite = true;
  for (int64_t e = 0; e < 3 * nd && finite; ++e) finite = std::isfinite(w.x[e]);
  if (!second.converged || !finite) {
    fail(second);
    return false;
  }
  return true;
}

}  // namespace rheompm
