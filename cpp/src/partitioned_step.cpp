// The partitioned GS4 MPM scheme (paper sec. 5.3, eqs. 22-26, and the free surface of sec. 5.4;
// derivation and deviations in docs/derivations.md, "Partitioned GS4"). It replaces the
// explicit stress and grid-update phases, like the semi-implicit schemes, with three solves:
//
//   viscous     the GS4 solve of implicit_step.cpp for the viscous and polymer stresses, without the
//               Tait pressure: (c_m M + K_visc) w = ..., its nodal abar_v = g + f_visc(w) / m
//               (re-solved with the separate contacts its v^{n+1} enters held, as the semi-implicit step)
//   unknowns    pressures q_j, p_p = sum_j N_j(x~_p) q_j: one per grid cell holding particles (P0,
//               pressure_space = cell) or trilinear on every second node (coarse-linear); trilinear
//               on every node admits a divergence-free checkerboard velocity with the quadratic
//               B-splines (docs/derivations.md); the free surface is the natural boundary of the weak
//               form, where n . sigma . n = 0 (eq. 28) holds weakly
//   poisson     the end velocity v^{n+1} = u* + k P E (E^T M E)^-1 E^T P A q (k = l5 dt / W1L6, u* the
//               end velocity of abar_v, P the wall/collider projection, E the wall ghosts' mirror,
//               A q = sum_p V_p p_p grad w_ip the pressure force) is divergence free in the weak sense:
//                   L q = A^T P E (E^T M E)^-1 E^T P A q = -A^T u* / k       (eq. 26, discrete)
//               SPD with a free surface; in a closed container singular (the constant), solved on the
//               mean-free subspace; matrix free, CG with Jacobi or a two-level multigrid cycle
//   finish      abar = abar_v + the pressure's part on the nodes; the particles' stresses from the w
//               that abar gives (its isochoric part for the polymer), their pressure p_p; the density
//               stays (incompressible)
//   volume      L s = sum_p N V (1 - J det(I + grad f)): a gradient field added to the displacement f
//               that moves the particles and updates F, so that their volume is kept (a position
//               projection; the velocities are not changed)
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <string>

#include "mpm_solver.hpp"
#include "steppers.hpp"
#include "rheompm/bspline.hpp"
#include "rheompm/eos.hpp"

namespace rheompm {

// ---- the partitioned GS4 step as its phases (paper sec. 5.3, eq. 26) ------------------------------
void PartitionedGs4Stepper::advance(Real dt, StepReport& report) {
  state.grid_from_particles(dt);             // predict x~, sort, P2G, v~ on the nodes
  partitioned_stress_and_force(dt, report);  // viscous/polymer solve, then the pressure Poisson solves
  if (!report.ok) return;
  if (state.heat_) state.solve_heat(dt, report);
  if (!report.ok) return;
  state.apply_boundaries(dt);
  state.prepare_transfer_back(dt);        // the nodal GS4-II update
  partitioned_shift_displacement();       // the displacement's volume correction
  state.particles_from_grid(dt, report);  // G2P, collide, clamp
}

namespace {
// The weight of corner (i, j, k) of a pressure stencil.
inline Real corner_weight(const PressureStencil& s, int i, int j, int k) { return s.w[0][i] * s.w[1][j] * s.w[2][k]; }
}  // namespace

// body(d, N) for each corner of the pressure stencil ls that is a pressure unknown d, N its weight.
template <class Body>
void PartitionedGs4Stepper::for_each_pressure_unknown(const PressureStencil& ls, Body&& body) const {
  for (int i = 0; i < ls.corners; ++i)
    for (int j = 0; j < ls.corners; ++j)
      for (int k = 0; k < ls.corners; ++k) {
        const int32_t d = pressure_.dof_of[state.corner_node(ls, i, j, k)];
        if (d >= 0) body(d, corner_weight(ls, i, j, k));
      }
}

bool MpmState::enters_solid(size_t node, size_t nb) const {
  const Real xi[3] = {node_position(nb, 0), node_position(nb, 1), node_position(nb, 2)};
  const Real x0[3] = {node_position(node, 0), node_position(node, 1), node_position(node, 2)};
  for (const Boundary& b : boundaries_) {
    const Real d = (xi[0] - b.point[0]) * b.normal[0] + (xi[1] - b.point[1]) * b.normal[1] + (xi[2] - b.point[2]) * b.normal[2];
    const Real d0 = (x0[0] - b.point[0]) * b.normal[0] + (x0[1] - b.point[1]) * b.normal[1] + (x0[2] - b.point[2]) * b.normal[2];
    if (d <= Real(1e-9) * grid_.dx && d < d0 - Real(1e-9) * grid_.dx) return true;
  }
  for (const Collider& col : colliders_) {
    const Real r2 = (xi[0] - col.t[0]) * (xi[0] - col.t[0]) + (xi[1] - col.t[1]) * (xi[1] - col.t[1]) +
                    (xi[2] - col.t[2]) * (xi[2] - col.t[2]);
    if (r2 > (col.bound_radius + grid_.dx) * (col.bound_radius + grid_.dx)) continue;
    if (col.sdf(xi, 0) <= 0) return true;
  }
  return false;
}

// ---- phase: pressure unknowns (the nodes that some particle's pressure stencil reaches) ----------
void PartitionedGs4Stepper::pressure_unknowns() {
  PressureWork& P = pressure_;
  const ImplicitWork& w = implicit_;
  if (P.dof_of.size() != state.nodes_.size()) P.dof_of.assign(state.nodes_.size(), -1);
  for (const uint32_t i : P.node_of) P.dof_of[i] = -1;
  P.node_of.clear();
  constexpr int32_t kReached = -2;
  state.for_each_block_colored([&](uint32_t p) {
    const PressureStencil s = pressure_stencil(p);
    for (int i = 0; i < s.corners; ++i)
      for (int j = 0; j < s.corners; ++j)
        for (int k = 0; k < s.corners; ++k)
          if (corner_weight(s, i, j, k) > 0) P.dof_of[state.corner_node(s, i, j, k)] = kReached;
  });
  // A node within a cell of a particle has mass, so the velocity unknowns' order (serial, by block)
  // numbers the pressure unknowns too: the same for any thread count.
  for (const uint32_t i : w.node_of)
    if (P.dof_of[i] == kReached) {
      P.dof_of[i] = int32_t(P.node_of.size());
      P.node_of.push_back(i);
    }
  const int64_t nq = int64_t(P.node_of.size());
  // The free surface is the weak form's natural boundary: no boundary term, so the whole traction
  // sigma . n, and with it eq. (28) n . sigma . n = 0, vanishes there in the weak sense (docs/derivations.md).
  int64_t surfaces = 0;
#pragma omp parallel for schedule(static) reduction(+ : surfaces)
  for (int64_t d = 0; d < nq; ++d) surfaces += state.on_free_surface(P.node_of[d], [&](size_t nb) { return P.dof_of[nb] >= 0; }, pressure_step());
  P.closed = surfaces == 0;
}

Real PartitionedGs4Stepper::pressure_at(size_t p, const std::vector<Real>& q) const {
  const PressureStencil ls = pressure_stencil(p);
  Real pp = 0;
  for_each_pressure_unknown(ls, [&](int32_t d, Real N) { pp += N * q[d]; });
  return pp;
}

// f = A q: the pressure force sum_p V_p p_p grad w_ip on the velocity unknowns, p_p = sum_j N_j q_j.
void PartitionedGs4Stepper::pressure_apply_gradient(const std::vector<Real>& q, std::vector<Real>& f) {
  const ImplicitWork& w = implicit_;
  std::fill(f.begin(), f.end(), Real(0));
  state.for_each_block_colored([&](uint32_t p) {
    const Real pp = pressure_at(p, q);
    if (pp == 0) return;
    const Real c = w.vol[p] * pp;
    const Stencil s = state.transfer_stencil(p);
    for_each_unknown_of_stencil(s, [&](int32_t d, const Real* gw, Real) {
      for (int a = 0; a < 3; ++a) f[3 * d + a] += c * gw[a];
    });
  });
}

// r = A^T u: the particles' divergence of the nodal velocity, N V-weighted onto the pressure unknowns.
void PartitionedGs4Stepper::pressure_apply_divergence(const std::vector<Real>& u, std::vector<Real>& r) {
  const ImplicitWork& w = implicit_;
  std::fill(r.begin(), r.end(), Real(0));
  state.for_each_block_colored([&](uint32_t p) {
    const Stencil s = state.transfer_stencil(p);
    Real div = 0;
    for_each_unknown_of_stencil(s, [&](int32_t d, const Real* gw, Real) {
      div += u[3 * d] * gw[0] + u[3 * d + 1] * gw[1] + u[3 * d + 2] * gw[2];
    });
    const Real c = w.vol[p] * div;
    for_each_pressure_unknown(pressure_stencil(p), [&](int32_t d, Real N) { r[d] += N * c; });
  });
}

// The velocity change P E (E^T M E)^-1 E^T P of a nodal force on the unknowns that G2P will see: the walls'
// and colliders' prescribed components drop out (P), and a ghost's mirrored components are not its own: after
// apply_boundaries it holds sign * its image's velocity, so the pair moves as one unknown of mass
// m_image + m_ghost under the sum of their forces (E^T folds, E mirrors; wall_ghosts). Without this the
// solve made a velocity divergence free that apply_boundaries then replaced at the ghosts.
void PartitionedGs4Stepper::pressure_masses() {
  PressureWork& P = pressure_;
  const ImplicitWork& w = implicit_;
  const int64_t nd = int64_t(w.node_of.size());
  P.inv_mass.resize(3 * nd);
#pragma omp parallel for schedule(static)
  for (int64_t d = 0; d < nd; ++d)
    for (int a = 0; a < 3; ++a) P.inv_mass[3 * d + a] = state.nodes_[w.node_of[d]].m;
  for (size_t k = 0; k < w.ghost_dof.size(); ++k) {  // serial: two ghosts may share an image
    const int32_t g = w.ghost_dof[k], im = w.ghost_image[k];
    for (int a = 0; a < 3; ++a)
      if (w.ghost_sign[3 * k + a] != 0 && im >= 0) P.inv_mass[3 * im + a] += state.nodes_[w.node_of[g]].m;
  }
#pragma omp parallel for schedule(static)
  for (int64_t i = 0; i < 3 * nd; ++i) P.inv_mass[i] = 1 / P.inv_mass[i];
}

void PartitionedGs4Stepper::pressure_velocity_change(std::vector<Real>& f) const {
  const PressureWork& P = pressure_;
  const ImplicitWork& w = implicit_;
  const int64_t nd = int64_t(w.node_of.size());
  const bool ghosts = !w.ghost_dof.empty();
  // P E^T (fold, then project): a ghost's force may land on a held component of its image, which must drop
  // it. Projecting before the fold (the first version) let it through, L was not symmetric (2 % of its
  // largest entry with a sticky floor between slip walls) and CG stalled.
  if (ghosts) fold_ghosts(f);
#pragma omp parallel for schedule(static)
  for (int64_t d = 0; d < nd; ++d) {
    Real* fd = &f[3 * d];
    project(w.fix[d], &w.normal[3 * d], fd);
    for (int a = 0; a < 3; ++a) fd[a] *= P.inv_mass[3 * d + a];
    project(w.fix[d], &w.normal[3 * d], fd);  // P again: D and P commute only for axis-aligned normals
  }
  if (ghosts) mirror_ghosts(f);
}

// The multigrid part of the Poisson solve's preconditioner (pressure_poisson): L acts like
// -V div(1/rho grad q) on the pressure lattice (spacing h = pressure_step() dx), which a 7-point Laplacian
// approximates at low frequencies: per unknown kappa_d = (sum_p N V_p)^2 / (sum_p N m_p h^2), h / rho in a
// full cell; a face between two unknowns weighs the harmonic mean of their kappa (a nearly empty surface
// cell does not take its full neighbour's). A lattice neighbour that holds no unknown is the free surface
// (q = 0 beyond it: Dirichlet, its face on the diagonal) unless the step there enters a wall or collider
// (Neumann: no face). Its coarse levels give the coarse-grid correction; L's own wider B-spline stencil
// (its diagonal is 0.2 of the Laplacian's) is left to the Jacobi smoothing of L.
void PartitionedGs4Stepper::pressure_multigrid_setup() {
  PressureWork& P = pressure_;
  const ImplicitWork& w = implicit_;
  const int64_t nq = int64_t(P.node_of.size());
  const int step = pressure_step();
  P.vol.assign(nq, 0);
  P.mass.assign(nq, 0);
  state.for_each_block_colored([&](uint32_t p) {
    for_each_pressure_unknown(pressure_stencil(p), [&](int32_t d, Real N) {
      P.vol[d] += N * w.vol[p];
      P.mass[d] += N * state.particles.mass[p];
    });
  });
  state.lattice_box(P.node_of, P.box, P.box_of, step);
  const size_t nb = P.box.size();
  MgLevel& L = P.mg.fine();
  L.reset(P.box.n);
  const Real h = step * state.grid_.dx;
  const auto kappa = [&](int64_t d) { return P.mass[d] > 0 ? P.vol[d] * P.vol[d] / (P.mass[d] * h * h) : Real(0); };
  const int64_t stride[3] = {int64_t(state.n_[1]) * state.n_[2], state.n_[2], 1};
#pragma omp parallel for schedule(static)
  for (int64_t d = 0; d < nq; ++d) {
    const int64_t b = P.box_of[d];
    L.active[b] = L.free[b] = 1;
    const size_t node = P.node_of[d];
    const int c[3] = {int(node / (size_t(state.n_[1]) * state.n_[2])), int((node / state.n_[2]) % state.n_[1]), int(node % state.n_[2])};
    for (int dir = 0; dir < 3; ++dir)
      for (int side = -1; side <= 1; side += 2) {
        const int at = c[dir] + side * step;
        if (at < 0 || at >= state.n_[dir]) continue;  // the padding: beyond every wall
        const size_t nb_node = size_t(int64_t(node) + side * step * stride[dir]);
        const int32_t e = P.dof_of[nb_node];
        if (e >= 0) {
          if (side > 0) {
            const Real kd = kappa(d), ke = kappa(e);
            L.w[3 * size_t(b) + dir] = kd + ke > 0 ? 2 * kd * ke / (kd + ke) : Real(0);
          }
        } else if (!state.enters_solid(node, nb_node)) {
          L.diag0[b] += kappa(d);
        }
      }
  }
  pressure_multigrid_calibrate(L);
  GridMultigrid::assemble_diagonal(L);
  P.mg.build();
  P.box_r.assign(nb, 0);
  P.box_z.assign(nb, 0);
}

// L's diagonal is a fixed fraction c0 of the Laplacian's inside the liquid (0.2 at 8 particles per cell:
// its B-spline stencil is wider), but not at the free surface, where the surface nodes' small masses make
// it larger than the surface faces' kappa says. With c0 the median over the cells with six neighbours,
// each cell's Dirichlet term becomes L_jj / c0 less its faces (measured on a falling block: 20 % fewer
// iterations than the kappa faces alone at 16 cells). No cell has six neighbours (a one-cell-thick
// scene): the kappa faces as they are.
void PartitionedGs4Stepper::pressure_multigrid_calibrate(MgLevel& L) const {
  const PressureWork& P = pressure_;
  const int64_t nq = int64_t(P.node_of.size());
  const GridIndex gi(L.n);
  const auto faces = [&](int64_t b, int* count) {
    int c[3];
    gi.coords(size_t(b), c);
    Real sum = 0;
    *count = 0;
    for (int dir = 0; dir < 3; ++dir) {
      if (c[dir] + 1 < L.n[dir] && L.active[b + gi.s[dir]]) sum += L.w[3 * b + dir], ++*count;
      if (c[dir] > 0 && L.active[b - gi.s[dir]]) sum += L.w[3 * (b - gi.s[dir]) + dir], ++*count;
    }
    return sum;
  };
  std::vector<Real> ratios;
  for (int64_t d = 0; d < nq; ++d) {
    int count;
    const Real f = faces(P.box_of[d], &count);
    if (count == 6 && L.diag0[P.box_of[d]] == 0 && f > 0) ratios.push_back(1 / (P.diag_inv[d] * f));
  }
  if (ratios.empty()) return;
  std::nth_element(ratios.begin(), ratios.begin() + ratios.size() / 2, ratios.end());
  const Real c0 = ratios[ratios.size() / 2];
#pragma omp parallel for schedule(static)
  for (int64_t d = 0; d < nq; ++d) {
    int count;
    const int64_t b = P.box_of[d];
    L.diag0[b] = std::max(Real(0), 1 / (P.diag_inv[d] * c0) - faces(b, &count));
  }
}

// The exact diagonal L_jj = sum_i |P_i (A e_j)_i|^2 / m_i of the Poisson operator: per pressure node,
// the column A e_j = sum_p V_p N_j(x~_p) grad w_ip over the particles of the stencil cells that hold it
// as a corner, accumulated on the velocity nodes it reaches (once per step; for the cell pressure the
// cost of about one operator application, for coarse-linear of eight).
void PartitionedGs4Stepper::pressure_jacobi_diagonal() {
  PressureWork& P = pressure_;
  const ImplicitWork& w = implicit_;
  const size_t np = state.particles.size();
  // Particles by the base node of their pressure stencil: a serial counting sort.
  P.cell_start.assign(state.nodes_.size() + 1, 0);
  P.cell_order.resize(np);
  P.cell_of.resize(np);
  for (size_t p = 0; p < np; ++p) {
    const PressureStencil s = pressure_stencil(p);
    P.cell_of[p] = uint32_t(state.node_index(s.base[0], s.base[1], s.base[2]));
    ++P.cell_start[P.cell_of[p] + 1];
  }
  for (size_t c = 0; c < state.nodes_.size(); ++c) P.cell_start[c + 1] += P.cell_start[c];
  P.cell_next.assign(P.cell_start.begin(), P.cell_start.end() - 1);
  for (size_t p = 0; p < np; ++p) P.cell_order[P.cell_next[P.cell_of[p]]++] = uint32_t(p);
  const int64_t nq = int64_t(P.node_of.size());
  P.diag_inv.resize(nq);
  constexpr int kHalf = 5, kWindow = 2 * kHalf + 1;  // velocity nodes within reach of a pressure node
  const int corners = pressure_corners();
#pragma omp parallel
  {
  std::vector<Real> col_store(kWindow * kWindow * kWindow * 3);
  const auto col = [&](int i, int j, int k) { return &col_store[3 * ((i * kWindow + j) * kWindow + k)]; };
#pragma omp for schedule(dynamic, 64)
  for (int64_t d = 0; d < nq; ++d) {
    const size_t node = P.node_of[d];
    const int c[3] = {int(node / (size_t(state.n_[1]) * state.n_[2])), int((node / state.n_[2]) % state.n_[1]), int(node % state.n_[2])};
    std::fill(col_store.begin(), col_store.end(), Real(0));
    const int step = pressure_step();
    for (int ci = 0; ci < corners; ++ci)  // the stencil bases of which the node is corner (ci, cj, ck)
      for (int cj = 0; cj < corners; ++cj)
        for (int ck = 0; ck < corners; ++ck) {
          const int b[3] = {c[0] - step * ci, c[1] - step * cj, c[2] - step * ck};
          if (b[0] < 0 || b[1] < 0 || b[2] < 0) continue;
          const size_t cell_index = state.node_index(b[0], b[1], b[2]);
          for (uint32_t t = P.cell_start[cell_index]; t < P.cell_start[cell_index + 1]; ++t) {
            const uint32_t p = P.cell_order[t];
            const PressureStencil ls = pressure_stencil(p);
            const Real N = corner_weight(ls, ci, cj, ck);
            if (N == 0) continue;
            const Real VN = w.vol[p] * N;
            const Stencil s = state.transfer_stencil(p);
            for (int i = 0; i < 3; ++i)
              for (int j = 0; j < 3; ++j)
                for (int k = 0; k < 3; ++k) {
                  Real* g = col(s.base[0] + i - c[0] + kHalf, s.base[1] + j - c[1] + kHalf, s.base[2] + k - c[2] + kHalf);
                  Real gw[3];
                  weight_gradient(s, i, j, k, gw);
                  for (int a = 0; a < 3; ++a) g[a] += VN * gw[a];
                }
          }
        }
    Real diag = 0;
    for (int i = 0; i < kWindow; ++i)
      for (int j = 0; j < kWindow; ++j)
        for (int k = 0; k < kWindow; ++k) {
          const int at[3] = {c[0] + i - kHalf, c[1] + j - kHalf, c[2] + k - kHalf};
          if (std::min({at[0], at[1], at[2]}) < 0 || at[0] >= state.n_[0] || at[1] >= state.n_[1] || at[2] >= state.n_[2]) continue;
          const int32_t v = w.dof_of[state.node_index(at[0], at[1], at[2])];
          if (v < 0) continue;
          Real* g = col(i, j, k);
          project(w.fix[v], &w.normal[3 * v], g);
          diag += (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]) / state.nodes_[w.node_of[v]].m;
        }
    P.diag_inv[d] = diag > 0 ? 1 / diag : Real(1);
  }
  }
}

// ---- phase: the pressure Poisson solve (false, with report filled, when it does not converge) ---
bool PartitionedGs4Stepper::pressure_solve(Real dt, StepReport& report) {
  PressureWork& P = pressure_;
  const ImplicitWork& w = implicit_;
  const Gs4Second& g = state.params.dynamics;
  const int64_t nd = int64_t(w.node_of.size());
  const Real k = g.l5 * dt / g.W1L6;  // v^{n+1} per unit abar
  const Real ratio = g.l5 / g.W2L5;   // v^{n+1} per unit w beyond v~ (implicit_unknowns' w prescriptions)
  // u*: the end velocity of abar_v; its prescribed components are the walls' and colliders' velocities.
  P.ubar.resize(3 * nd);
#pragma omp parallel for schedule(static)
  for (int64_t d = 0; d < nd; ++d) {
    const Node& n = state.nodes_[w.node_of[d]];
    Real* u = &P.ubar[3 * d];
    Real t[3];
    for (int a = 0; a < 3; ++a) {
      const Real v_end = n.v[a] + g.l4 * dt * n.a[a];
      u[a] = v_end + k * (n.abar[a] - n.a[a]);
      t[a] = u[a] - (v_end + ratio * (w.wfix[3 * d + a] - n.v[a] - g.W1L4 * dt * n.a[a]));
    }
    if (!w.fix[d]) continue;
    Real free_part[3] = {t[0], t[1], t[2]};
    project(w.fix[d], &w.normal[3 * d], free_part);
    for (int a = 0; a < 3; ++a) u[a] -= t[a] - free_part[a];
  }
  mirror_ghosts(P.ubar);
  return pressure_project(P.ubar, k, report);
}

// Solves A^T P M^-1 P A q = -A^T u / k for pressure.q: the nodal velocity u + k P M^-1 A q is then
// divergence free in the weak sense. False (report filled) when CG does not converge.
bool PartitionedGs4Stepper::pressure_project(const std::vector<Real>& u, Real k, StepReport& report) {
  PressureWork& P = pressure_;
  const ImplicitWork& w = implicit_;
  const int64_t nq = int64_t(P.node_of.size());
  P.force.resize(3 * w.node_of.size());
  P.rhs.resize(nq);
  pressure_masses();
  pressure_jacobi_diagonal();
  if (use_pressure_multigrid()) pressure_multigrid_setup();
  pressure_apply_divergence(u, P.rhs);
#pragma omp parallel for schedule(static)
  for (int64_t d = 0; d < nq; ++d) P.rhs[d] = -P.rhs[d] / k;
  return pressure_poisson(report, 0);
}

// Solves L q = b (b in pressure_.rhs, overwritten; L = A^T P E (E^T M E)^-1 E^T P A) for pressure_.q
// with the masses and the diagonal of this step, to the linear tolerance or the residual abs_floor.
// False (report filled) when CG does not converge.
bool PartitionedGs4Stepper::pressure_poisson(StepReport& report, Real abs_floor) {
  PressureWork& P = pressure_;
  const int64_t nq = int64_t(P.node_of.size());
  P.tmp.resize(nq);
  // In a closed container L has the constant pressure in its null space (its level is free, as in any
  // incompressible flow without a free surface): b is projected onto the range (mean removed: the net
  // divergence, a boundary flux that a closed box cannot have) and so is every operator and
  // preconditioner output, so that CG stays in the mean-free subspace where L is definite. The pressure
  // then has zero mean; nothing is pinned.
  if (P.closed) std::fill(P.tmp.begin(), P.tmp.end(), Real(1));
  const auto remove_mean = [&](std::vector<Real>& x) {
    if (!P.closed || nq == 0) return;
    const Real mean = deterministic_dot(x, P.tmp, P.krylov.partial) / Real(nq);
#pragma omp parallel for schedule(static)
    for (int64_t d = 0; d < nq; ++d) x[d] -= mean;
  };
  const auto apply_L = [&](const std::vector<Real>& x, std::vector<Real>& y) {
    pressure_apply_gradient(x, P.force);
    pressure_velocity_change(P.force);
    pressure_apply_divergence(P.force, y);
    remove_mean(y);
  };
  P.q.resize(nq);
  remove_mean(P.rhs);
  const auto jacobi = [&](const std::vector<Real>& r, std::vector<Real>& z, Real omega) {
#pragma omp parallel for schedule(static)
    for (int64_t d = 0; d < nq; ++d) z[d] = omega * P.diag_inv[d] * r[d];
  };
  // Multigrid: the symmetric two-level cycle z = S (pre), z += 2 C (r - L z), z += S (r - L z) with S the
  // damped Jacobi of L itself and C the coarse-grid correction of the 7-point Laplacian
  // (pressure_multigrid_setup; GridMultigrid::add_coarse_correction, a V-cycle from level 1). Two more
  // products with L per iteration. kSmoothing * lambda_max(D^-1 L) stays below 2 (measured 1.5 in the
  // one-cell-thick column, 2.4 - 2.9 in 3D), so the cycle is symmetric positive definite.
  constexpr Real kSmoothing = Real(0.5), kCoarseScale = 2;
  const bool multigrid = use_pressure_multigrid();
  if (multigrid) {
    P.mg_z.resize(nq);
    P.mg_t.resize(nq);
  }
  const auto precondition = [&](const std::vector<Real>& r, std::vector<Real>& z) {
    if (!multigrid) {
      jacobi(r, z, 1);
      remove_mean(z);
      return;
    }
    jacobi(r, P.mg_z, kSmoothing);
    apply_L(P.mg_z, P.mg_t);
#pragma omp parallel for schedule(static)
    for (int64_t d = 0; d < nq; ++d) P.box_r[P.box_of[d]] = r[d] - P.mg_t[d];
    std::fill(P.box_z.begin(), P.box_z.end(), Real(0));
    P.mg.add_coarse_correction(P.box_r, P.box_z);
#pragma omp parallel for schedule(static)
    for (int64_t d = 0; d < nq; ++d) P.mg_t[d] = P.box_z[P.box_of[d]];
    remove_mean(P.mg_t);  // a closed container: the singular Laplacian's correction may carry a constant
#pragma omp parallel for schedule(static)
    for (int64_t d = 0; d < nq; ++d) P.mg_z[d] += kCoarseScale * P.mg_t[d];
    apply_L(P.mg_z, P.mg_t);
#pragma omp parallel for schedule(static)
    for (int64_t d = 0; d < nq; ++d) P.mg_t[d] = r[d] - P.mg_t[d];
    jacobi(P.mg_t, z, kSmoothing);
#pragma omp parallel for schedule(static)
    for (int64_t d = 0; d < nq; ++d) z[d] += P.mg_z[d];
    remove_mean(z);
  };
  const Real bnorm = std::sqrt(deterministic_dot(P.rhs, P.rhs, P.krylov.partial));
  KrylovControl control{state.params.linear_tol, state.params.linear_max_iter,
                        std::max(abs_floor, Real(1e-13) * bnorm)};
  control.zero_guess = true;  // from q = 0, without the product L 0
  const KrylovInfo info = pcg(DenseSpace{nq, P.krylov.partial}, apply_L, precondition, P.rhs, P.q, control, P.krylov);
  report.pressure_iterations += info.iterations;
  report.linear_iterations += info.iterations;
  report.linear_residual = std::max(report.linear_residual, info.residual);
  bool finite = true;
  for (int64_t d = 0; d < nq && finite; ++d) finite = std::isfinite(P.q[d]);
  if (!info.converged || !finite) {
    report.ok = false;
    report.quantity = "p (the pressure Poisson solve did not converge: " + std::to_string(info.iterations) +
                      " iterations, relative residual " + std::to_string(info.residual) +
                      "; raise solver.linear_max_iterations or lower the step)";
    return false;
  }
  return true;
}

// ---- phase: the pressure force into abar; the stresses and the particles' pressure -------------
// The density is not integrated: the liquid is incompressible, and the continuity equation with the
// particle divergence (which the solve holds at zero only in the weak, cell-summed sense) would drift
// by tens of percent at free surfaces and walls, taking the quadrature volumes V = m / rho with it.
// The non-local stress is advanced with the algorithmic velocity w + W2L5 dt / W1L6 dabar that holds the
// pressure's part, the velocity the liquid moves with, not with the viscous solve's w: that one carries
// the divergence of v^n (the P2G of the particles' velocities), which at a sticky plate is about U / dx
// every step; the polymer integrated it as a compression that the motion never made and its backbone
// stretch Lambda^2 = 1 + tr(sigma_NL) / (3 G0) fell through zero (the XPP drop at 96 cells, issue 10).
// What the weak constraint leaves of a particle's divergence the polymer does not see either (the isochoric
// part; docs/derivations.md, "The polymer sees the projected, isochoric motion").
void PartitionedGs4Stepper::pressure_finish(Real dt) {
  PressureWork& P = pressure_;
  ImplicitWork& w = implicit_;
  const Gs4Second& g = state.params.dynamics;
  const int64_t nd = int64_t(w.node_of.size());
  const Real w_per_abar = g.W2L5 * dt / g.W1L6;
  pressure_apply_gradient(P.q, P.force);
  pressure_velocity_change(P.force);
#pragma omp parallel for schedule(static)
  for (int64_t d = 0; d < nd; ++d)
    for (int a = 0; a < 3; ++a) {
      state.nodes_[w.node_of[d]].abar[a] += P.force[3 * d + a];
      w.x[3 * d + a] += w_per_abar * P.force[3 * d + a];
    }
  implicit_particles_finish(dt, true);
  const int64_t np = int64_t(state.particles.size());
#pragma omp parallel for schedule(static)
  for (int64_t p = 0; p < np; ++p) state.particles.pressure[p] = pressure_at(p, P.q);
}

// ---- phase: the volume correction of the displacement ------------------------------------------
// r = per pressure unknown sum_p N V_p (1 / J_p - det(I + grad f_p)): what the displacement f (which
// moves the particles and updates F) leaves of each particle's volume ratio from 1 at the step's end.
void PartitionedGs4Stepper::pressure_volume_defect(const std::vector<Real>& f, std::vector<Real>& r) {
  const ImplicitWork& w = implicit_;
  std::fill(r.begin(), r.end(), Real(0));
  state.for_each_block_colored([&](uint32_t p) {
    const Stencil s = state.transfer_stencil(p);
    Mat3 dF = zero3();
    for_each_unknown_of_stencil(s, [&](int32_t d, const Real* gw, Real) {
      for (int a = 0; a < 3; ++a)
        for (int c = 0; c < 3; ++c) dF(a, c) += f[3 * d + a] * gw[c];
    });
    const Real c = w.vol[p] * (1 - state.particles.J[p] * det3(identity3() + dF));
    for_each_pressure_unknown(pressure_stencil(p), [&](int32_t d, Real N) { r[d] += N * c; });
  });
}

// The pressure makes v^{n+1} divergence free, but the particles move, and F is updated, by the GS4
// displacement f = l1 dt v^n + l2 dt^2 a^n + l3 dt^2 da, which also holds v^n and a^n: the P2G of the
// particles' velocities, not divergence free (most at walls and on impact), and a straight-line step of a
// divergence-free field still changes volume at second order (det(I + grad f) = 1 - |sym grad f|^2 / 2
// + ...). A second Poisson solve with the same operator adds to f a gradient field P E (E^T M E)^-1 E^T P A s
// that brings every cell's particles to J = 1 at the step's end, in the weak sense and linearized about f:
// A^T df = sum_p N V (1 / J_p - det(I + grad f_p)); the velocities are not changed (a position projection,
// as RATTLE's for position constraints, docs/derivations.md).
bool PartitionedGs4Stepper::partitioned_volume_correction(Real dt, StepReport& report) {
  PressureWork& P = pressure_;
  const ImplicitWork& w = implicit_;
  const Gs4Second& g = state.params.dynamics;
  const int64_t nd = int64_t(w.node_of.size());
  // f of the final state: the history part plus l3 / l5 dt v^{n+1}, v^{n+1} = u* + k dv (dv = the pressure's
  // abar increment in pressure_.force); with its prescribed components this is what prepare_transfer_back
  // will compute after apply_boundaries.
  const Real k = g.l5 * dt / g.W1L6;
  const Real h1 = (g.l1 - g.l3 / g.l5) * dt, h2 = (g.l2 - g.l3 * g.l4 / g.l5) * dt * dt, e = g.l3 / g.l5 * dt;
  P.shift.resize(3 * nd);
#pragma omp parallel for schedule(static)
  for (int64_t d = 0; d < nd; ++d) {
    const Node& n = state.nodes_[w.node_of[d]];
    for (int a = 0; a < 3; ++a)
      P.shift[3 * d + a] = h1 * n.v[a] + h2 * n.a[a] + e * (P.ubar[3 * d + a] + k * P.force[3 * d + a]);
  }
  pressure_volume_defect(P.shift, P.rhs);
  // The defect is a volume per cell: a volume ratio within 1e-2 linear_tolerance of 1 (the rms over the
  // cells) is as good as the solve can tell, and a liquid at rest has no more than round-off to correct.
  // (||b|| of a defect eps in every cell is eps V / sqrt(cells), V the liquid's volume.)
  Real volume = 0;
  for (const Real v : w.vol) volume += v;
  const Real floor = Real(1e-2) * state.params.linear_tol * volume / std::sqrt(std::max(Real(1), Real(P.node_of.size())));
  if (!pressure_poisson(report, floor)) return false;
  pressure_apply_gradient(P.q, P.shift);
  pressure_velocity_change(P.shift);
  return true;
}

// After prepare_transfer_back: the volume correction joins the displacement G2P reads.
void PartitionedGs4Stepper::partitioned_shift_displacement() {
  const PressureWork& P = pressure_;
  const ImplicitWork& w = implicit_;
  const int64_t nd = int64_t(w.node_of.size());
  if (P.shift.size() != size_t(3 * nd)) return;
#pragma omp parallel for schedule(static)
  for (int64_t d = 0; d < nd; ++d)
    for (int a = 0; a < 3; ++a) state.nodes_[w.node_of[d]].f[a] += P.shift[3 * d + a];
}

// Part of initialize_rates: a pressure-consistent start. The initial velocity is projected (its
// divergence, which the first step would otherwise remove in one dt-dependent impulse, removed at t = 0:
// a particle takes the G2P of its node's correction), and the rest state's acceleration abar = f/m + g
// gets the pressure that keeps it divergence free (eq. 26 at dt -> 0), so that a_0 holds the pressure's part.
void PartitionedGs4Stepper::partitioned_initial_projection(StepReport& report) {
  if (!implicit_coefficients(0, false, report)) return;
  implicit_unknowns(1);  // only the numbering and the constraints are used, which do not depend on dt
  pressure_unknowns();
  PressureWork& P = pressure_;
  const ImplicitWork& w = implicit_;
  const int64_t nd = int64_t(w.node_of.size());
  std::vector<Real> u(3 * nd), dv(3 * nd);
  for (int pass = 0; pass < 2; ++pass) {  // 0: the velocity, 1: the acceleration
    for (int64_t d = 0; d < nd; ++d)
      for (int a = 0; a < 3; ++a) u[3 * d + a] = pass == 0 ? state.nodes_[w.node_of[d]].v[a] : state.nodes_[w.node_of[d]].abar[a];
    mirror_ghosts(u);
    if (!pressure_project(u, 1, report)) return;
    pressure_apply_gradient(P.q, P.force);
    pressure_velocity_change(P.force);
    for (int64_t d = 0; d < nd; ++d)
      for (int a = 0; a < 3; ++a) {
        if (pass == 0) dv[3 * d + a] = P.force[3 * d + a];
        else state.nodes_[w.node_of[d]].abar[a] += P.force[3 * d + a];
      }
  }
  const int64_t np = int64_t(state.particles.size());
#pragma omp parallel for schedule(static)
  for (int64_t p = 0; p < np; ++p) {
    const Stencil s = state.transfer_stencil(p);
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j)
        for (int k = 0; k < 3; ++k) {
          const int32_t d = w.dof_of[state.corner_node(s, i, j, k)];
          if (d < 0) continue;
          const Real wt = s.w[0][i] * s.w[1][j] * s.w[2][k];
          for (int a = 0; a < 3; ++a) state.particles.v[3 * p + a] += wt * dv[3 * d + a];
        }
    state.particles.pressure[p] = pressure_at(p, P.q);
    state.particles.density_rate[p] = 0;  // incompressible (pressure_finish)
  }
}

void PartitionedGs4Stepper::partitioned_stress_and_force(Real dt, StepReport& report) {
  static const size_t stress_phase =
      size_t(std::find(state.phase_names().begin(), state.phase_names().end(), "stress") - state.phase_names().begin());
  ScopedSeconds timer(state.phase_seconds_[stress_phase]);
  if (!implicit_coefficients(dt, false, report)) return;
  if (!implicit_contact_solve(dt, report)) return;
  implicit_contact_friction(dt);
  implicit_node_accelerations(dt);  // abar_v; the particles' stresses wait for the pressure (pressure_finish)
  pressure_unknowns();
  pressure_.shift.clear();
  if (!pressure_solve(dt, report)) return;
  pressure_finish(dt);
  if (!partitioned_volume_correction(dt, report)) return;
}

}  // namespace rheompm
