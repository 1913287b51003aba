// The thermal coupling of the MPM step (paper sec. 6.1.2, eqs. 38-44): P2G of the heat quantities onto
// the heat grid's nodes (only the occupied ones), the nodal boundary conditions, the C-F heat solve with
// its transfer-defect repeats (docs/derivations.md, "Temperature on the particles").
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

// Heat sums with the weight w m c (eq. 31 weights by m; with one c per material the two agree, and
// m c makes sum_i rho_c_i T_i h^3 equal sum_p m_p c_p T_p exactly, so the transfers conserve heat).
// With latent heat the nodes also sum m, m H and m c / c_eff(T_p) (the capacity, below), and T'
// enters as the heat power m c_eff T' (so that sum rho_c_i T'_i h^3 is the particles' power).
// The filled volume fraction sum w V_p / h^3 scales the faces' conduction (a partly filled surface
// node would otherwise conduct as if full: docs/derivations.md, "surface-node conduction").
void MpmState::p2g_heat(Real dt) {
  HeatGrid& h = *heat_;
  for_each_listed(heat_nodes_, [&](size_t i) { clear_heat_node(i); });
  find_heat_nodes();
  for_each_listed(heat_nodes_, [&](size_t i) { clear_heat_node(i); });
  const Real fill_predict = params.heat.W1L4 * dt;
  for_each_block_colored([&](uint32_t p) {
    const Stencil s = transfer_stencil(p);
    const ThermalMaterial& tm = materials_[particles.material[p]].thermal;
    const Real mc = particles.mass[p] * tm.c, T = particles.T[p], rate = particles.T_rate[p];
    // The volume share at t_{n+W1}, where the stencil is: the density predicted along its rate.
    const Real rho_pred = particles.density[p] + fill_predict * particles.density_rate[p];
    const Real fill = particles.mass[p] / rho_pred * inv_dx_ * inv_dx_ * inv_dx_;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j)
        for (int k = 0; k < 3; ++k) {
          const size_t idx = heat_node(s.base[0] + i, s.base[1] + j, s.base[2] + k);
          const Real wn = s.w[0][i] * s.w[1][j] * s.w[2][k], w = wn * mc;
          h.rho_c[idx] += w;
          h.T[idx] += w * T;
          h.T_rate[idx] += (latent_ ? wn * particles.mass[p] * effective_heat_capacity(tm, T) : w) * rate;
          h.k[idx] += w * tm.k;
          h.ft[idx] += w * tm.ft;
          h.tau[idx] += w * tm.tau;
          h.fill[idx] += wn * fill;
          if (latent_) {
            node_m_[idx] += wn * particles.mass[p];
            node_H_[idx] += wn * particles.mass[p] * enthalpy(tm, T);
            node_r_[idx] += w / effective_heat_capacity(tm, T);
          }
        }
    if (!carries_q_) return;
    // q_NL component d to the faces of direction d with the stencil shifted by half a cell: the same
    // m c weighting as T, so a uniform q_NL is transferred exactly (docs/derivations.md).
    for (int d = 0; d < 3; ++d) {
      const Stencil f = transfer_stencil(p, d);
      const Real q = particles.q_nl[3 * p + d], qr = particles.q_nl_rate[3 * p + d];
      for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j)
          for (int k = 0; k < 3; ++k) {
            const size_t fi = 3 * heat_node(f.base[0] + i, f.base[1] + j, f.base[2] + k) + d;
            const Real w = f.w[0][i] * f.w[1][j] * f.w[2][k] * mc;
            face_mc_[fi] += w;
            h.q[fi] += w * q;
            h.q_rate[fi] += w * qr;
          }
    }
  });
}

// The nodes of the active blocks in increasing index order (with q_NL also the blocks below them: a
// face stencil, shifted down by half a cell, reaches one node layer lower). Blocks sorted by
// (bx, by, bz) give it per x-slab of blocks and node layer i, per row of blocks (one by) and node
// row j, as the blocks' runs of k.
void MpmState::find_heat_nodes() {
  std::vector<uint32_t> blocks = active_blocks_;
  if (carries_q_) {
    const size_t stride[3] = {size_t(blocks_[1]) * blocks_[2], size_t(blocks_[2]), 1};
    for (const uint32_t b : active_blocks_) {
      const int c[3] = {int(b / stride[0]), int((b / stride[1]) % blocks_[1]), int(b % blocks_[2])};
      for (int d = 0; d < 3; ++d)
        if (c[d] > 0) blocks.push_back(uint32_t(b - stride[d]));
    }
    std::sort(blocks.begin(), blocks.end());
    blocks.erase(std::unique(blocks.begin(), blocks.end()), blocks.end());
  }
  heat_nodes_.clear();
  const size_t nb = blocks.size();
  const auto bx_of = [&](size_t t) { return int(blocks[t] / (size_t(blocks_[1]) * blocks_[2])); };
  const auto by_of = [&](size_t t) { return int((blocks[t] / blocks_[2]) % blocks_[1]); };
  for (size_t a = 0, slab_end; a < nb; a = slab_end) {
    for (slab_end = a; slab_end < nb && bx_of(slab_end) == bx_of(a);) ++slab_end;
    const int bx = bx_of(a);
    for (int i = bx * kBlock; i < std::min(n_[0], (bx + 1) * kBlock); ++i)
      for (size_t r = a, row_end; r < slab_end; r = row_end) {
        for (row_end = r; row_end < slab_end && by_of(row_end) == by_of(r);) ++row_end;
        const int by = by_of(r);
        for (int j = by * kBlock; j < std::min(n_[1], (by + 1) * kBlock); ++j)
          for (size_t t = r; t < row_end; ++t) {
            const int bz = int(blocks[t] % blocks_[2]);
            for (int k = bz * kBlock; k < std::min(n_[2], (bz + 1) * kBlock); ++k)
              heat_nodes_.push_back(int(heat_node(i, j, k)));
          }
      }
  }
}

// Node i to the state of a node no particle reaches: no heat capacity (inactive), no material, no flux.
void MpmState::clear_heat_node(size_t i) {
  HeatGrid& h = *heat_;
  h.rho_c[i] = h.T[i] = h.T_rate[i] = h.k[i] = h.ft[i] = h.tau[i] = h.fill[i] = h.source[i] = h.h_conv[i] = 0;
  h.T_amb[i] = 0;
  h.active[i] = h.fixed[i] = 0;
  for (int d = 0; d < 3; ++d) h.q[3 * i + d] = h.q_rate[3 * i + d] = 0;
  if (carries_q_)
    for (int d = 0; d < 3; ++d) face_mc_[3 * i + d] = 0;
  if (latent_) node_m_[i] = node_H_[i] = node_r_[i] = node_dH_[i] = 0;
}

// Face d of node i sits at x_i + (h/2) e_d, so its B-spline weight at X is the node weight at X - e_d/2.
void MpmState::p2g_heat_source() {
  HeatGrid& h = *heat_;
  for_each_listed(heat_nodes_, [&](size_t i) { h.source[i] = 0; });
  if (!params.viscous_heating) return;
  const Real inv_vol = inv_dx_ * inv_dx_ * inv_dx_;
  for_each_block_colored([&](uint32_t p) {
    const Stencil s = transfer_stencil(p);
    const Real power = viscous_power_[p] * inv_vol;
    for_each_heat_corner(s, [&](size_t idx, Real w) { h.source[idx] += w * power; });
  });
}

// Normalized nodal T, T' and material; nodes with heat capacity are active (the rest insulate);
// active nodes of a fixed-temperature wall hold its T (Dirichlet); faces of active nodes towards
// empty nodes lose heat by convection when surface_h > 0, and so do convective walls.
void MpmState::heat_grid_from_particles() {
  HeatGrid& h = *heat_;
  const Real inv_vol = inv_dx_ * inv_dx_ * inv_dx_;
  for_each_listed(heat_nodes_, [&](size_t i) {
    const Real mc = h.rho_c[i];
    h.active[i] = mc > 0;
    h.fixed[i] = 0;
    if (!(mc > 0)) return;  // inactive: not in the system
    const Real inv = 1 / mc;
    h.T[i] *= inv;
    h.T_rate[i] *= latent_ ? node_r_[i] / (mc * node_m_[i]) : inv;  // latent: power / capacity
    h.k[i] *= inv;
    h.ft[i] = std::min(Real(1), h.ft[i] * inv);
    h.tau[i] *= inv;
    // Latent heat: a node's heat Q goes to its particles as Q / M per unit mass (g2p_heat), which
    // moves the m c-weighted T_i by Q sum(w m c / c_eff) / (M sum w m c): the capacity is that ratio.
    // The GS4 balance conserves sum rho_c T only if sum rho_c T' = 0, hence T' from the power.
    h.rho_c[i] = (latent_ ? mc * node_m_[i] / node_r_[i] : mc) * inv_vol;
    int c[3];
    h.index().coords(i, c);
    const size_t node = node_index(c[0], c[1], c[2]);  // the MPM grid's index
    if (const int b = constrained_[node]; b && boundaries_[b - 1].has_temperature) {
      h.fixed[i] = 1;
      h.T[i] = boundaries_[b - 1].temperature;
      h.T_rate[i] = 0;
    }
    if (const int c = colliders_.empty() ? 0 : collider_of_[node]; c && colliders_[c - 1].has_temperature) {
      h.fixed[i] = 1;
      h.T[i] = colliders_[c - 1].temperature;
      h.T_rate[i] = 0;
    }
  });
  const GridIndex& id = h.index();
  for_each_listed(heat_nodes_, [&](size_t i) {
    h.h_conv[i] = 0;
    h.T_amb[i] = params.ambient_T;
    int c[3];
    id.coords(i, c);
    if (carries_q_) {
      // Faces between two active nodes carry q_NL (the grid zeroes the others in its step too; here
      // also, so that the FLIP increments of those faces are zero).
      for (int d = 0; d < 3; ++d) {
        const size_t f = 3 * size_t(i) + d;
        const bool open = h.active[i] && c[d] + 1 < n_[d] && h.active[id.up(i, c, d)] && face_mc_[f] > 0;
        h.q[f] = open ? h.q[f] / face_mc_[f] : 0;
        h.q_rate[f] = open ? h.q_rate[f] / face_mc_[f] : 0;
      }
    }
    if (!h.active[i]) return;
    if (params.surface_h > 0) {
      int open = 0;
      for (int d = 0; d < 3; ++d) {
        open += c[d] > 0 && !h.active[id.down(i, c, d)];
        open += c[d] + 1 < n_[d] && !h.active[id.up(i, c, d)];
      }
      h.h_conv[i] = open * params.surface_h;
    }
    const int b = constrained_[node_index(c[0], c[1], c[2])];
    if (!b || !(boundaries_[b - 1].h_conv > 0)) return;
    // A convective wall acts on its outermost node layer (signed distance in (-dx, 0]), one node per
    // dx^2 of wall. 2 fill scales it by the covered share of that dx^2: the layer on the wall plane of
    // a body resting there is half filled, so the weights sum to the contact area (derivations.md).
    const Boundary& w = boundaries_[b - 1];
    Real dist = 0;
    for (int a = 0; a < 3; ++a) dist += (grid_origin_[a] + c[a] * grid_.dx - w.point[a]) * w.normal[a];
    if (dist <= -grid_.dx * (1 - Real(1e-9))) return;
    const Real hw = w.h_conv * std::min(Real(1), 2 * h.fill[i]);
    if (!(hw > 0)) return;
    h.T_amb[i] = (h.h_conv[i] * h.T_amb[i] + hw * w.T_ambient) / (h.h_conv[i] + hw);  // one Robin term
    h.h_conv[i] += hw;
  });
  // The solve's nodes: the active ones (P2G reached only the active blocks).
  std::vector<int> active;
  for (const int i : heat_nodes_)
    if (h.active[i]) active.push_back(i);
  h.set_nodes(std::move(active));
}

// The particles advance T by their own GS4-I step of dT_p/dt = G2P(rbar) (g2p_heat), so the
// implicit part of the prediction they see is b P2G(G2P(dT')), not the grid's b dT'. The solve is
// repeated (thermal.transfer_corrections times) with the difference of the two as a source,
// rho c (S rbar - rbar), S = P2G G2P (mc-weighted), rbar = T' + W1L6 dT' - the last defect: the
// right-hand side the last solve balanced. Without it the particle temperature converges at first
// order in dt (docs/derivations.md, "Temperature on the particles"). The source sums to zero over
// the free nodes, so heat is still conserved. The repeated solve reuses the system
// (HeatGrid::step_again): only its right-hand side changes, by the change of this source.
void MpmState::transfer_defect_source() {
  HeatGrid& h = *heat_;
  const Real W1L6 = params.heat.W1L6;
  heat_rbar_.resize(h.size());
  heat_smooth_.resize(h.size());
  for_each_listed(heat_nodes_, [&](size_t i) {
    heat_rbar_[i] = h.active[i] && !h.fixed[i]
                        ? heat_rate0_[i] + W1L6 * (h.T_rate[i] - heat_rate0_[i]) - heat_defect_[i] : 0;
    heat_smooth_[i] = 0;
  });
  for_each_block_colored([&](uint32_t p) {
    const Stencil s = transfer_stencil(p);
    Real rbar = 0;
    for_each_heat_corner(s, [&](size_t idx, Real w) { rbar += w * heat_rbar_[idx]; });
    const Real mc = particles.mass[p] * materials_[particles.material[p]].thermal.c * rbar;
    for_each_heat_corner(s, [&](size_t idx, Real w) { heat_smooth_[idx] += w * mc; });
  });
  const Real inv_vol = inv_dx_ * inv_dx_ * inv_dx_;
  for_each_listed(heat_nodes_, [&](size_t i) {
    if (!h.active[i] || h.fixed[i]) {
      heat_smooth_[i] = 0;
      return;
    }
    // The defect S rbar - rbar per unit rate; g2p_heat takes it back out of the solved algorithmic
    // rate to get the right-hand side itself.
    const Real defect = heat_smooth_[i] * inv_vol / h.rho_c[i] - heat_rbar_[i];
    heat_smooth_[i] = h.rho_c[i] * (defect - heat_defect_[i]);  // the change of the source
    heat_defect_[i] = defect;
  });
}

// The nodal T, T', q_NL, q_NL' as heat_grid_from_particles left them (before the first solve).
void MpmState::restore_heat_state() {
  HeatGrid& h = *heat_;
  for_each_listed(heat_nodes_, [&](size_t i) {
    h.T[i] = heat_T0_[i];
    h.T_rate[i] = heat_rate0_[i];
    if (carries_q_)
      for (int d = 0; d < 3; ++d) {
        h.q[3 * i + d] = heat_q0_[3 * i + d];
        h.q_rate[3 * i + d] = heat_q_rate0_[3 * i + d];
      }
  });
}

// ---- phase: the semi-implicit GS4-I C-F heat solve on the nodes (sec. 6.1.2, docs/heat.md) ------
void MpmState::solve_heat(Real dt, StepReport& report) {
  PhaseTimer timer(phase_seconds_, kHeat);
  p2g_heat_source();
  heat_grid_from_particles();
  {
    const size_t nn = heat_->size();
    heat_T0_.resize(nn);
    heat_rate0_.resize(nn);
    heat_defect_.resize(nn);
    if (carries_q_) {
      heat_q0_.resize(3 * nn);
      heat_q_rate0_.resize(3 * nn);
    }
    for_each_listed(heat_nodes_, [&](size_t i) {
      heat_defect_[i] = 0;
      heat_T0_[i] = heat_->T[i];
      heat_rate0_[i] = heat_->T_rate[i];
      if (carries_q_)
        for (int d = 0; d < 3; ++d) {
          heat_q0_[3 * i + d] = heat_->q[3 * i + d];
          heat_q_rate0_[3 * i + d] = heat_->q_rate[3 * i + d];
        }
    });
  }
  KrylovInfo info = heat_->step(dt);
  for (int pass = 0; pass < params.heat_transfer_corrections && !latent_ && info.converged; ++pass) {
    transfer_defect_source();
    restore_heat_state();
    const KrylovInfo again = heat_->step_again(heat_smooth_);
    info.iterations += again.iterations;
    info.converged = again.converged;
    info.residual = again.residual;
  }
  if (latent_) {
    // Heat gained per unit mass, Q_i / M_i with Q_i = rho_c_i h^3 dT_i (what the grid conserves),
    // and the new specific enthalpy (sum w m H + Q_i) / M_i. Fixed nodes are walls: not used.
    HeatGrid& h = *heat_;
    const Real vol = grid_.dx * grid_.dx * grid_.dx;
    for_each_listed(heat_nodes_, [&](size_t i) {
      if (!h.active[i] || h.fixed[i]) {
        node_dH_[i] = node_H_[i] = 0;
        return;
      }
      node_dH_[i] = h.rho_c[i] * vol * (h.T[i] - heat_T0_[i]) / node_m_[i];
      node_H_[i] = node_H_[i] / node_m_[i] + node_dH_[i];
    });
  }
  report.heat_iterations = info.iterations;
  if (!info.converged) {
    report.ok = false;
    report.quantity = "T (the heat solve did not converge: " + std::to_string(info.iterations) +
                      " iterations, relative residual " + std::to_string(info.residual) + ")";
  }
}

}  // namespace rheompm
