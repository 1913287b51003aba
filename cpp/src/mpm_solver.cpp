// One explicit GS4 MPM step (paper sec. 6.1, with the deviations listed in docs/derivations.md):
//   predict -> sort -> P2G -> normalize -> stress+force -> grid update -> boundaries -> G2P -> clamp
// Scatter phases run over 4^3-cell blocks in 8 colours so that no two threads write one node:
// no atomics, and sums happen in a fixed order, so results do not depend on the thread count.
#include "mpm_solver.hpp"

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

#include "rheompm/bspline.hpp"
#include "rheompm/walls.hpp"

namespace rheompm {

namespace {
constexpr int kBlock = 4;  // cells per block edge; >= 2 keeps same-colour stencils disjoint
constexpr int kPad = 2;    // grid cells outside each wall
// The step's loops hand out work in chunks as threads ask for it (dynamic schedule), not in one share per
// thread: a thread descheduled by another process on its core delays the others by at most a chunk at
// the phase's barrier. Each iteration writes only its own particle or block, and the reductions are min,
// max and integer sums, so the results do not depend on which thread takes which chunk.
constexpr int kParticleChunk = 2048;
constexpr int kBlockChunk = 8;  // blocks of 4^3 nodes
// A node's 3-vector and a stencil's sums of them in one 4-lane register (the 4th lane unused): the
// gathers keep their 18-27 sums in registers instead of spilling scalars to the stack, and one
// instruction does x, y and z (docs/performance.md, "Issue 14, 2026-12-18").
#if defined(__GNUC__)
typedef Real Lanes __attribute__((vector_size(4 * sizeof(Real))));
#else
struct Lanes {
  Real l[4];
  Real operator[](int i) const { return l[i]; }
  friend Lanes operator*(Lanes a, Real b) { return {{a.l[0] * b, a.l[1] * b, a.l[2] * b, a.l[3] * b}}; }
  friend Lanes operator*(Real b, Lanes a) { return a * b; }
  friend Lanes operator+(Lanes a, Lanes b) { return {{a.l[0] + b.l[0], a.l[1] + b.l[1], a.l[2] + b.l[2], a.l[3] + b.l[3]}}; }
  Lanes& operator+=(Lanes b) { return *this = *this + b; }
};
#endif
// Lanes of p[0..3]: p[3] must be readable (a following field of the same node); its lane is ignored.
inline Lanes load_lanes(const Real* p) {
  Lanes v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

struct PhaseTimer {
  std::vector<double>& acc;
  int phase;
  double t0;
  PhaseTimer(std::vector<double>& a, int p) : acc(a), phase(p), t0(omp_get_wtime()) {}
  ~PhaseTimer() { acc[phase] += omp_get_wtime() - t0; }
};
enum Phase { kBackup, kPredict, kSort, kP2G, kNormalize, kStress, kHeat, kGridUpdate, kBoundaries, kG2P, kCollide, kNumPhases };
}  // namespace

void Particles::resize(size_t n) {
  x.resize(3 * n);
  v.resize(3 * n);
  a.resize(3 * n);
  C.resize(carries_C ? 9 * n : 0);
  F.resize(carries_F ? 9 * n : 0);
  sigma_nl.resize(carries_sigma_nl ? 6 * n : 0);
  sigma_nl_rate.resize(carries_sigma_nl ? 6 * n : 0);
  sigma_l.resize(6 * n);
  mass.resize(n);
  volume0.resize(n);
  J.resize(n);
  pressure.resize(n);
  density.resize(n);
  density_rate.resize(n);
  T.resize(carries_T ? n : 0);
  T_rate.resize(carries_T ? n : 0);
  q_nl.resize(carries_q_nl ? 3 * n : 0);
  q_nl_rate.resize(carries_q_nl ? 3 * n : 0);
  material.resize(n);
  id.resize(n);
}

namespace {
// scratch holds the permuted copy in data's element type (every element type here is trivially copyable
// and at most as aligned as Real).
template <class T>
void permute_array(std::vector<T>& data, const std::vector<uint32_t>& order, size_t cols, std::vector<Real>& scratch) {
  static_assert(std::is_trivially_copyable<T>::value && alignof(T) <= alignof(Real), "scratch holds any particle array");
  if (data.empty()) return;  // not carried by this scene
  const int64_t n = int64_t(order.size());
  // Columns per pass: a pass reads and writes only its own columns, so they can go a few at a time.
  const size_t column_words = (size_t(n) * sizeof(T) + sizeof(Real) - 1) / sizeof(Real);
  if (scratch.size() < column_words) scratch.resize(column_words);  // reused: fresh pages cost more than the copy
  const size_t width = std::min(cols, scratch.size() * sizeof(Real) / (size_t(n) * sizeof(T)));
  T* out = reinterpret_cast<T*>(scratch.data());
  for (size_t c0 = 0; c0 < cols; c0 += width) {
    const size_t w = std::min(width, cols - c0);
#pragma omp parallel for schedule(static)
    for (int64_t q = 0; q < n; ++q)
      for (size_t c = 0; c < w; ++c) out[q * w + c] = data[size_t(order[q]) * cols + c0 + c];
    // Copy back rather than swap: the arrays keep their addresses, so numpy views stay valid.
    if (w == cols) {
      std::memcpy(data.data(), out, data.size() * sizeof(T));
    } else {
#pragma omp parallel for schedule(static)
      for (int64_t q = 0; q < n; ++q)
        for (size_t c = 0; c < w; ++c) data[size_t(q) * cols + c0 + c] = out[q * w + c];
    }
  }
}
}  // namespace

void Particles::permute(const std::vector<uint32_t>& order, std::vector<Real>& scratch) {
  permute_array(x, order, 3, scratch);
  permute_array(v, order, 3, scratch);
  permute_array(a, order, 3, scratch);
  permute_array(C, order, 9, scratch);
  permute_array(F, order, 9, scratch);
  permute_array(sigma_nl, order, 6, scratch);
  permute_array(sigma_nl_rate, order, 6, scratch);
  permute_array(sigma_l, order, 6, scratch);
  permute_array(mass, order, 1, scratch);
  permute_array(volume0, order, 1, scratch);
  permute_array(J, order, 1, scratch);
  permute_array(pressure, order, 1, scratch);
  permute_array(density, order, 1, scratch);
  permute_array(density_rate, order, 1, scratch);
  permute_array(T, order, 1, scratch);
  permute_array(T_rate, order, 1, scratch);
  permute_array(q_nl, order, 3, scratch);
  permute_array(q_nl_rate, order, 3, scratch);
  permute_array(material, order, 1, scratch);
  permute_array(id, order, 1, scratch);
}

const std::vector<std::string>& Solver::phase_names() {
  static const std::vector<std::string> names = {"backup", "predict", "sort", "p2g", "normalize", "stress",
                                                 "heat_solve", "grid_update", "boundaries", "g2p", "collide"};
  return names;
}

Solver::Solver(const GridSpec& grid, const SolverParams& p, std::vector<Material> materials,
               std::vector<Boundary> boundaries)
    : params(p), grid_(grid), materials_(std::move(materials)), boundaries_(std::move(boundaries)) {
  if (!(grid.dx > 0)) throw std::invalid_argument("grid spacing dx must be positive");
  if (boundaries_.size() > 254) throw std::invalid_argument("at most 254 boundaries");
  inv_dx_ = 1 / grid.dx;
  for (int a = 0; a < 3; ++a) {
    if (!(grid.size[a] > 0)) throw std::invalid_argument("domain size must be positive");
    const int cells = static_cast<int>(std::ceil(grid.size[a] * inv_dx_ - 1e-9));
    n_[a] = cells + 2 * kPad + 1;
    grid_origin_[a] = grid.origin[a] - kPad * grid.dx;
    blocks_[a] = (n_[a] + kBlock - 1) / kBlock;
  }
  nodes_.resize(size_t(n_[0]) * n_[1] * n_[2]);
  constrained_.reset(n_);
  // constrained_: the first boundary whose half-space contains a node (its temperature and convection);
  // the velocity constraint takes every such boundary (the node's wall set).
  wall_set_of_.reset(n_);
  wall_set_start_ = {0, 0};
  std::map<std::vector<uint8_t>, uint16_t> set_index;
  std::vector<uint8_t> walls;
  for (int i = 0; i < n_[0]; ++i)
    for (int j = 0; j < n_[1]; ++j)
      for (int k = 0; k < n_[2]; ++k) {
        const Real xi[3] = {grid_origin_[0] + i * grid.dx, grid_origin_[1] + j * grid.dx, grid_origin_[2] + k * grid.dx};
        walls.clear();
        for (size_t b = 0; b < boundaries_.size(); ++b) {
          const Boundary& w = boundaries_[b];
          const Real d = (xi[0] - w.point[0]) * w.normal[0] + (xi[1] - w.point[1]) * w.normal[1] +
                         (xi[2] - w.point[2]) * w.normal[2];
          if (d <= Real(1e-9) * grid.dx) walls.push_back(static_cast<uint8_t>(b));
        }
        if (walls.empty()) continue;
        if (walls.size() > size_t(kMaxWallsPerNode))
          throw std::invalid_argument("more than " + std::to_string(kMaxWallsPerNode) + " boundaries meet at one node");
        const size_t node = node_index(i, j, k);
        constrained_.set(node, static_cast<uint8_t>(walls[0] + 1));
        auto found = set_index.find(walls);
        if (found == set_index.end()) {
          if (set_index.size() + 1 >= 65535) throw std::invalid_argument("too many distinct wall combinations");
          wall_set_walls_.insert(wall_set_walls_.end(), walls.begin(), walls.end());
          wall_set_start_.push_back(static_cast<uint32_t>(wall_set_walls_.size()));
          found = set_index.emplace(walls, static_cast<uint16_t>(wall_set_start_.size() - 2)).first;
        }
        wall_set_of_.set(node, found->second);
      }
  if (params.wall_ghosts)
    find_ghost_nodes();
  else
    ghost_of_.reset(n_);
  block_start_.resize(size_t(blocks_[0]) * blocks_[1] * blocks_[2] + 1);
  phase_seconds_.assign(kNumPhases, 0.0);
  for (const Material& m : materials_) nonlocal_stress_ = nonlocal_stress_ || has_nonlocal_stress(m.viscosity);
  if (params.thermal) {
    heat_ = std::make_unique<HeatGrid>(n_[0], n_[1], n_[2], grid.dx);
    heat_->params = params.heat;
    heat_->tol = params.heat_tol;
    heat_->max_iter = params.heat_max_iter;
    for (const Boundary& b : boundaries_) walls_convect_ = walls_convect_ || b.h_conv > 0;
    for (const Material& m : materials_) carries_q_ = carries_q_ || (m.thermal.tau > 0 && m.thermal.ft < 1);
    for (const Material& m : materials_) latent_ = latent_ || m.thermal.latent_heat > 0;
  }
  particles.carries_F = false;
  for (const Material& m : materials_) particles.carries_F = particles.carries_F || (heat_ && m.thermal.has_solid);
  particles.carries_C = params.transfer == kTransferApic;
  particles.carries_sigma_nl = nonlocal_stress_;
  particles.carries_T = params.thermal;
  particles.carries_q_nl = carries_q_;
}

void Solver::reset_timers() { std::fill(phase_seconds_.begin(), phase_seconds_.end(), 0.0); }

// ---- phase: predict the algorithmic position x~ (eq. 30) --------------------------------------
void Solver::predict(Real dt) {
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
void Solver::smooth_pressures(Real) {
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
void Solver::place_for_transfer(size_t p, const Real xp[3]) {
  int blk[3];
  for (int a = 0; a < 3; ++a) {
    const Real lo = grid_.origin[a] - Real(0.5) * grid_.dx, hi = grid_.origin[a] + grid_.size[a] + Real(0.5) * grid_.dx;
    x_pred_[3 * p + a] = std::min(std::max(xp[a], lo), hi);
    blk[a] = static_cast<int>(std::floor((x_pred_[3 * p + a] - grid_origin_[a]) * inv_dx_ - Real(0.5))) / kBlock;
  }
  block_of_[p] = static_cast<uint32_t>((size_t(blk[0]) * blocks_[1] + blk[1]) * blocks_[2] + blk[2]);
}

// ---- phase: counting sort of particles by block (stable, so the order is deterministic) -------
void Solver::sort_by_block() {
  PhaseTimer timer(phase_seconds_, kSort);
  // Parallel counting sort: each thread counts and places a contiguous chunk of particles, and a
  // thread's particles go after those of lower threads in every block, so the order is the stable
  // serial order whatever the thread count.
  const size_t np = particles.size(), nb = block_start_.size() - 1;
  const int threads = omp_get_max_threads();
  cursor_.assign(size_t(threads) * nb, 0u);  // per thread: count, then write position, per block
  order_.resize(np);
#pragma omp parallel num_threads(threads)
  {
    const int t = omp_get_thread_num(), nt = omp_get_num_threads();
    const size_t lo = np * t / nt, hi = np * (t + 1) / nt;
    uint32_t* mine = &cursor_[size_t(t) * nb];
    for (size_t p = lo; p < hi; ++p) ++mine[block_of_[p]];
#pragma omp barrier
#pragma omp single
    {
      uint32_t running = 0;
      for (size_t b = 0; b < nb; ++b) {
        block_start_[b] = running;
        for (int u = 0; u < nt; ++u) {
          const uint32_t count = cursor_[size_t(u) * nb + b];
          cursor_[size_t(u) * nb + b] = running;
          running += count;
        }
      }
      block_start_[nb] = running;
    }
    for (size_t p = lo; p < hi; ++p) order_[mine[block_of_[p]]++] = static_cast<uint32_t>(p);
  }
  // Stencils of particles in block b reach into b and b + 1 along each axis: those blocks are active.
  active_blocks_.clear();
  for (int bx = 0; bx < blocks_[0]; ++bx)
    for (int by = 0; by < blocks_[1]; ++by)
      for (int bz = 0; bz < blocks_[2]; ++bz) {
        bool active = false;
        for (int d = 0; d < 8 && !active; ++d) {
          const int sx = bx - (d & 1), sy = by - ((d >> 1) & 1), sz = bz - ((d >> 2) & 1);
          if (sx < 0 || sy < 0 || sz < 0) continue;
          const size_t b = (size_t(sx) * blocks_[1] + sy) * blocks_[2] + sz;
          active = block_start_[b + 1] > block_start_[b];
        }
        if (active) active_blocks_.push_back(static_cast<uint32_t>((size_t(bx) * blocks_[1] + by) * blocks_[2] + bz));
      }
}

template <class Body>
void Solver::for_each_node_of_block(uint32_t b, Body&& body) const {
  const int bz = int(b % blocks_[2]), by = int((b / blocks_[2]) % blocks_[1]), bx = int(b / (size_t(blocks_[2]) * blocks_[1]));
  for (int i = bx * kBlock; i < std::min(n_[0], (bx + 1) * kBlock); ++i)
    for (int j = by * kBlock; j < std::min(n_[1], (by + 1) * kBlock); ++j)
      for (int k = bz * kBlock; k < std::min(n_[2], (bz + 1) * kBlock); ++k) body(node_index(i, j, k));
}

template <class Body>
void Solver::for_each_active_node(Body&& body) {
  const int64_t count = int64_t(active_blocks_.size());
#pragma omp parallel for schedule(dynamic, kBlockChunk)
  for (int64_t t = 0; t < count; ++t) {
    for_each_node_of_block(active_blocks_[t], [&](size_t idx) { body(idx, nodes_[idx]); });
  }
}

// ---- phase: P2G of m, m v^n, m a^n at the predicted weights (eq. 31) ----------------
void Solver::p2g(Real dt) {
  PhaseTimer timer(phase_seconds_, kP2G);
  for_each_active_node([](size_t, Node& n) { std::memset(static_cast<void*>(&n), 0, sizeof(Node)); });
  const bool apic = params.transfer == kTransferApic;
  const bool smooth = params.smooth_pressure && !pressure_smooth_.empty();
  for_each_block_colored([&](uint32_t p) {
    const Stencil s = transfer_stencil(p);
    // Copied to locals: stores to nodes could alias the particle arrays and force reloads.
    const Real m = particles.mass[p];
    const Real v[3] = {particles.v[3 * p], particles.v[3 * p + 1], particles.v[3 * p + 2]};
    const Real acc[3] = {particles.a[3 * p], particles.a[3 * p + 1], particles.a[3 * p + 2]};
    // APIC: the momentum of node i is m (v_p + C_p (x_i - x~_p)); off[a][c] = x_i - x~_p along a.
    Real Cp[9] = {0, 0, 0, 0, 0, 0, 0, 0, 0}, off[3][3];
    if (apic) {
      for (int e = 0; e < 9; ++e) Cp[e] = particles.C[9 * p + e];
      for (int a = 0; a < 3; ++a)
        for (int c = 0; c < 3; ++c) off[a][c] = grid_origin_[a] + (s.base[a] + c) * grid_.dx - x_pred_[3 * p + a];
    }
    const Real pm = smooth ? m * pressure_smooth_[p] : Real(0);  // the particle's own pressure here
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) {
        const Real wij = s.w[0][i] * s.w[1][j];
        Node* row = &nodes_[node_index(s.base[0] + i, s.base[1] + j, s.base[2])];
        for (int k = 0; k < 3; ++k) {
          const Real wm = wij * s.w[2][k] * m;
          Node& n = row[k];
          Real va[3] = {v[0], v[1], v[2]};
          if (apic)
            for (int r = 0; r < 3; ++r) va[r] += Cp[3 * r] * off[0][i] + Cp[3 * r + 1] * off[1][j] + Cp[3 * r + 2] * off[2][k];
          n.m += wm;
          n.v[0] += wm * va[0];
          n.v[1] += wm * va[1];
          n.v[2] += wm * va[2];
          n.p_m += wij * s.w[2][k] * pm;
          n.a[0] += wm * acc[0];
          n.a[1] += wm * acc[1];
          n.a[2] += wm * acc[2];
        }
      }
  });
  if (heat_) p2g_heat(dt);
}

// Heat sums with the weight w m c (eq. 31 weights by m; with one c per material the two agree, and
// m c makes sum_i rho_c_i T_i h^3 equal sum_p m_p c_p T_p exactly, so the transfers conserve heat).
// With latent heat the nodes also sum m, m H and m c / c_eff(T_p) (the capacity, below), and T'
// enters as the heat power m c_eff T' (so that sum rho_c_i T'_i h^3 is the particles' power).
// The filled volume fraction sum w V_p / h^3 scales the faces' conduction (a partly filled surface
// node would otherwise conduct as if full: docs/derivations.md, "surface-node conduction").
void Solver::p2g_heat(Real dt) {
  HeatGrid& h = *heat_;
  const int64_t nn = int64_t(h.size());
  if (carries_q_) face_mc_.resize(h.q.size());
  if (latent_) {
    node_m_.resize(h.size());
    node_H_.resize(h.size());
    node_r_.resize(h.size());
  }
  // Zeroed in parallel: these passes over the dense grid were serial (issue 11 item 4d).
#pragma omp parallel for schedule(static)
  for (int64_t i = 0; i < nn; ++i) {
    h.rho_c[i] = h.T[i] = h.T_rate[i] = h.k[i] = h.ft[i] = h.tau[i] = h.fill[i] = 0;
    for (int d = 0; d < 3; ++d) h.q[3 * i + d] = h.q_rate[3 * i + d] = 0;
    if (carries_q_)
      for (int d = 0; d < 3; ++d) face_mc_[3 * i + d] = 0;
    if (latent_) node_m_[i] = node_H_[i] = node_r_[i] = 0;
  }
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
          const size_t idx = node_index(s.base[0] + i, s.base[1] + j, s.base[2] + k);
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
            const size_t fi = 3 * node_index(f.base[0] + i, f.base[1] + j, f.base[2] + k) + d;
            const Real w = f.w[0][i] * f.w[1][j] * f.w[2][k] * mc;
            face_mc_[fi] += w;
            h.q[fi] += w * q;
            h.q_rate[fi] += w * qr;
          }
    }
  });
}

// Face d of node i sits at x_i + (h/2) e_d, so its B-spline weight at X is the node weight at X - e_d/2.
void Solver::p2g_heat_source() {
  HeatGrid& h = *heat_;
  const int64_t nn = int64_t(h.size());
#pragma omp parallel for schedule(static)
  for (int64_t i = 0; i < nn; ++i) h.source[i] = 0;
  if (!params.viscous_heating) return;
  const Real inv_vol = inv_dx_ * inv_dx_ * inv_dx_;
  for_each_block_colored([&](uint32_t p) {
    const Stencil s = transfer_stencil(p);
    const Real power = viscous_power_[p] * inv_vol;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j)
        for (int k = 0; k < 3; ++k)
          h.source[node_index(s.base[0] + i, s.base[1] + j, s.base[2] + k)] +=
              s.w[0][i] * s.w[1][j] * s.w[2][k] * power;
  });
}

// Normalized nodal T, T' and material; nodes with heat capacity are active (the rest insulate);
// active nodes of a fixed-temperature wall hold its T (Dirichlet); faces of active nodes towards
// empty nodes lose heat by convection when surface_h > 0, and so do convective walls.
void Solver::heat_grid_from_particles() {
  HeatGrid& h = *heat_;
  const Real inv_vol = inv_dx_ * inv_dx_ * inv_dx_;
  const int64_t nn = int64_t(h.size());
#pragma omp parallel for schedule(static)
  for (int64_t i = 0; i < nn; ++i) {
    const Real mc = h.rho_c[i];
    h.active[i] = mc > 0;
    h.fixed[i] = 0;
    if (!(mc > 0)) {
      h.rho_c[i] = 1;  // unused: inactive nodes are not in the system
      h.ft[i] = 1;
      h.fill[i] = 1;
      continue;
    }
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
    if (const int b = constrained_[i]; b && boundaries_[b - 1].has_temperature) {
      h.fixed[i] = 1;
      h.T[i] = boundaries_[b - 1].temperature;
      h.T_rate[i] = 0;
    }
    if (const int c = colliders_.empty() ? 0 : collider_of_[i]; c && colliders_[c - 1].has_temperature) {
      h.fixed[i] = 1;
      h.T[i] = colliders_[c - 1].temperature;
      h.T_rate[i] = 0;
    }
  }
  const int64_t sx = int64_t(n_[1]) * n_[2], sy = n_[2];
#pragma omp parallel for schedule(static)
  for (int64_t i = 0; i < nn; ++i) {
    h.h_conv[i] = 0;
    h.T_amb[i] = params.ambient_T;
    const int c[3] = {int(i / sx), int((i / sy) % n_[1]), int(i % n_[2])};
    const int64_t stride[3] = {sx, sy, 1};
    if (carries_q_) {
      // Faces between two active nodes carry q_NL (the grid zeroes the others in its step too; here
      // also, so that the FLIP increments of those faces are zero).
      for (int d = 0; d < 3; ++d) {
        const size_t f = 3 * size_t(i) + d;
        const bool open = h.active[i] && c[d] + 1 < n_[d] && h.active[i + stride[d]] && face_mc_[f] > 0;
        h.q[f] = open ? h.q[f] / face_mc_[f] : 0;
        h.q_rate[f] = open ? h.q_rate[f] / face_mc_[f] : 0;
      }
    }
    if (!h.active[i]) continue;
    if (params.surface_h > 0) {
      int open = 0;
      for (int d = 0; d < 3; ++d) {
        open += c[d] > 0 && !h.active[i - stride[d]];
        open += c[d] + 1 < n_[d] && !h.active[i + stride[d]];
      }
      h.h_conv[i] = open * params.surface_h;
    }
    const int b = constrained_[i];
    if (!b || !(boundaries_[b - 1].h_conv > 0)) continue;
    // A convective wall acts on its outermost node layer (signed distance in (-dx, 0]), one node per
    // dx^2 of wall. 2 fill scales it by the covered share of that dx^2: the layer on the wall plane of
    // a body resting there is half filled, so the weights sum to the contact area (derivations.md).
    const Boundary& w = boundaries_[b - 1];
    Real dist = 0;
    for (int a = 0; a < 3; ++a) dist += (grid_origin_[a] + c[a] * grid_.dx - w.point[a]) * w.normal[a];
    if (dist <= -grid_.dx * (1 - Real(1e-9))) continue;
    const Real hw = w.h_conv * std::min(Real(1), 2 * h.fill[i]);
    if (!(hw > 0)) continue;
    h.T_amb[i] = (h.h_conv[i] * h.T_amb[i] + hw * w.T_ambient) / (h.h_conv[i] + hw);  // one Robin term
    h.h_conv[i] += hw;
  }
}

// The particles advance T by their own GS4-I step of dT_p/dt = G2P(rbar) (g2p_heat), so the
// implicit part of the prediction they see is b P2G(G2P(dT')), not the grid's b dT'. The solve is
// repeated (thermal.transfer_corrections times) with the difference of the two as a source,
// rho c (S rbar - rbar), S = P2G G2P (mc-weighted), rbar = T' + W1L6 dT' - the last defect: the
// right-hand side the last solve balanced. Without it the particle temperature converges at first
// order in dt (docs/derivations.md, "Temperature on the particles"). The source sums to zero over
// the free nodes, so heat is still conserved. The repeated solve reuses the system
// (HeatGrid::step_again): only its right-hand side changes, by the change of this source.
void Solver::transfer_defect_source() {
  HeatGrid& h = *heat_;
  const int64_t nn = int64_t(h.size());
  const Real W1L6 = params.heat.W1L6;
  heat_rbar_.resize(nn);
  heat_smooth_.assign(nn, 0);
#pragma omp parallel for schedule(static)
  for (int64_t i = 0; i < nn; ++i)
    heat_rbar_[i] = h.active[i] && !h.fixed[i]
                        ? heat_rate0_[i] + W1L6 * (h.T_rate[i] - heat_rate0_[i]) - heat_defect_[i] : 0;
  for_each_block_colored([&](uint32_t p) {
    const Stencil s = transfer_stencil(p);
    Real rbar = 0;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j)
        for (int k = 0; k < 3; ++k)
          rbar += s.w[0][i] * s.w[1][j] * s.w[2][k] * heat_rbar_[node_index(s.base[0] + i, s.base[1] + j, s.base[2] + k)];
    const Real mc = particles.mass[p] * materials_[particles.material[p]].thermal.c * rbar;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j)
        for (int k = 0; k < 3; ++k)
          heat_smooth_[node_index(s.base[0] + i, s.base[1] + j, s.base[2] + k)] += s.w[0][i] * s.w[1][j] * s.w[2][k] * mc;
  });
  const Real inv_vol = inv_dx_ * inv_dx_ * inv_dx_;
#pragma omp parallel for schedule(static)
  for (int64_t i = 0; i < nn; ++i) {
    if (!h.active[i] || h.fixed[i]) {
      heat_smooth_[i] = 0;
      continue;
    }
    // The defect S rbar - rbar per unit rate; g2p_heat takes it back out of the solved algorithmic
    // rate to get the right-hand side itself.
    const Real defect = heat_smooth_[i] * inv_vol / h.rho_c[i] - heat_rbar_[i];
    heat_smooth_[i] = h.rho_c[i] * (defect - heat_defect_[i]);  // the change of the source
    heat_defect_[i] = defect;
  }
}

// The nodal T, T', q_NL, q_NL' as heat_grid_from_particles left them (before the first solve).
void Solver::restore_heat_state() {
  HeatGrid& h = *heat_;
  const int64_t nn = int64_t(h.size());
#pragma omp parallel for schedule(static)
  for (int64_t i = 0; i < nn; ++i) {
    h.T[i] = heat_T0_[i];
    h.T_rate[i] = heat_rate0_[i];
    if (carries_q_)
      for (int d = 0; d < 3; ++d) {
        h.q[3 * i + d] = heat_q0_[3 * i + d];
        h.q_rate[3 * i + d] = heat_q_rate0_[3 * i + d];
      }
  }
}

// ---- phase: the semi-implicit GS4-I C-F heat solve on the nodes (sec. 6.1.2, docs/heat.md) ------
void Solver::solve_heat(Real dt, StepReport& report) {
  PhaseTimer timer(phase_seconds_, kHeat);
  p2g_heat_source();
  heat_grid_from_particles();
  {
    const int64_t nn = int64_t(heat_->size());
    heat_T0_.resize(nn);
    heat_rate0_.resize(nn);
    heat_defect_.assign(nn, 0);
    if (carries_q_) {
      heat_q0_.resize(3 * nn);
      heat_q_rate0_.resize(3 * nn);
    }
#pragma omp parallel for schedule(static)
    for (int64_t i = 0; i < nn; ++i) {
      heat_T0_[i] = heat_->T[i];
      heat_rate0_[i] = heat_->T_rate[i];
      if (carries_q_)
        for (int d = 0; d < 3; ++d) {
          heat_q0_[3 * i + d] = heat_->q[3 * i + d];
          heat_q_rate0_[3 * i + d] = heat_->q_rate[3 * i + d];
        }
    }
  }
  HeatSolveInfo info = heat_->step(dt);
  for (int pass = 0; pass < params.heat_transfer_corrections && !latent_ && info.converged; ++pass) {
    transfer_defect_source();
    restore_heat_state();
    const HeatSolveInfo again = heat_->step_again(heat_smooth_);
    info.iterations += again.iterations;
    info.converged = again.converged;
    info.residual = again.residual;
  }
  if (latent_) {
    // Heat gained per unit mass, Q_i / M_i with Q_i = rho_c_i h^3 dT_i (what the grid conserves),
    // and the new specific enthalpy (sum w m H + Q_i) / M_i. Fixed nodes are walls: not used.
    HeatGrid& h = *heat_;
    const Real vol = grid_.dx * grid_.dx * grid_.dx;
    node_dH_.resize(h.size());
    const int64_t nn = int64_t(h.size());
#pragma omp parallel for schedule(static)
    for (int64_t i = 0; i < nn; ++i) {
      if (!h.active[i] || h.fixed[i]) {
        node_dH_[i] = node_H_[i] = 0;
        continue;
      }
      node_dH_[i] = h.rho_c[i] * vol * (h.T[i] - heat_T0_[i]) / node_m_[i];
      node_H_[i] = node_H_[i] / node_m_[i] + node_dH_[i];
    }
  }
  report.heat_iterations = info.iterations;
  if (!info.converged) {
    report.ok = false;
    report.quantity = "T (the heat solve did not converge: " + std::to_string(info.iterations) +
                      " iterations, relative residual " + std::to_string(info.residual) + ")";
  }
}

// ---- phase: momentum sums to nodal v^n, a^n, and the predicted v~ ------------------------------
void Solver::normalize_grid(Real dt) {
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

// The same for the nodes inside a collider (after mark_collider_nodes): v^n relative to the solid's
// velocity and a^n (the solid's acceleration taken as zero) lose what the contact forbids, so a sticky
// node's displacement is the solid's own, l1 dt v_s.
void Solver::constrain_collider_state(Real dt) {
  if (colliders_.empty()) return;
  const Real c_v = params.dynamics.W1L4 * dt;
  for_each_active_node([&](size_t i, Node& n) {
    const int c = collider_of_[i];
    if (!c || n.m <= 0) return;
    const Collider& col = colliders_[c - 1];
    const Real xi[3] = {node_position(i, 0), node_position(i, 1), node_position(i, 2)};
    Real normal[3], vc[3], rel[3];
    col.sdf(xi, Real(0.5) * grid_.dx, normal);
    col.velocity_at(xi, vc);
    for (int a = 0; a < 3; ++a) rel[a] = n.v[a] - vc[a];
    contact_velocity(col.type, 0, normal, rel);
    contact_velocity(col.type, 0, normal, n.a);
    for (int a = 0; a < 3; ++a) {
      n.v[a] = vc[a] + rel[a];
      n.v_pred[a] = n.v[a] + c_v * n.a[a];
    }
  });
}

// Part of normalize: the nodal v^n and a^n (and so v~, and the displacement that moves particles and
// updates F) satisfy the walls too, not only v^{n+1}: wall nodes lose what their walls forbid (no
// friction: that acts in the update), ghosts mirror their images. Otherwise the stress phase sees a
// velocity through the wall, and the wall nodes move by 0.47 dt v_n (rho_inf = 0.5) while their new
// velocity is held at zero.
void Solver::constrain_grid_state(Real dt) {
  if (boundaries_.empty()) return;
  const Real c_v = params.dynamics.W1L4 * dt;
  for_each_active_node([&](size_t i, Node& n) {
    if (!wall_set_of_[i] || ghost_of_[i] || n.m <= 0) return;
    constrain_node(i, false, n.v);
    constrain_node(i, false, n.a);
    for (int a = 0; a < 3; ++a) n.v_pred[a] = n.v[a] + c_v * n.a[a];
  });
  if (ghosts_.empty()) return;
  for_each_active_node([&](size_t i, Node& n) {
    if (!ghost_of_[i] || n.m <= 0) return;
    const Ghost& gh = ghosts_[ghost_of_[i] - 1];
    const Node& im = nodes_[gh.mirror];
    for (int a = 0; a < 3; ++a) {
      if (gh.sign[a] != 0) {
        n.v[a] = im.m > 0 ? gh.sign[a] * im.v[a] : Real(0);
        n.a[a] = im.m > 0 ? gh.sign[a] * im.a[a] : Real(0);
      }
      n.v_pred[a] = n.v[a] + c_v * n.a[a];
    }
  });
}

// ---- phase: gradients, F~, pressure, viscous stresses, sigma_NL update, force scatter ----------
// (eqs. 32-35 and the first half of eq. 36; sigma_NL is advanced per particle, see derivations)
void Solver::stress_and_force(Real dt, StepReport& report) {
  PhaseTimer timer(phase_seconds_, kStress);
  const Gs4Second& g = params.dynamics;
  const Gs4First& gs = params.stress;
  const bool density_from_J = params.density_mode == kDensityFromJ;
  const Real c_x1 = g.W1L1 * dt, c_x2 = g.W2L2 * dt * dt;
  const HeatStepCoeffs heat_coeffs = heat_step_coeffs(params.heat, dt);
  int64_t bad = std::numeric_limits<int64_t>::max();
  std::string bad_what;
  const auto F_of = [&](size_t p) {
    Mat3 F;
    for (int e = 0; e < 9; ++e) F.m[e] = particles.F[9 * p + e];
    return F;
  };
  const bool surface_pressure = params.free_surface_pressure == kSurfacePressureNormalStress;
  if (surface_pressure) mark_free_surface_nodes();
  for_each_block_colored([&](uint32_t p) {
    const Stencil s = transfer_stencil(p);
    const Material& mat = materials_[particles.material[p]];
    // The temperature at t_{n+W1} (eq. 30) decides the phase and the viscosity.
    const Real T_pred = predicted_temperature(p, heat_coeffs);
    const bool solid = heat_ && is_solid(mat.thermal, T_pred);
    // Velocity gradient at t_{n+W1} (of v~_i = v_i + W1L4 dt a_i) and the gradient of the displacement
    // to x~ (W1L1 dt v_i + W2L2 dt^2 a_i), which gives the predicted density (and F~ for a solid).
    // Column c of each gradient is a sum of nodal vectors times gw[c] (Lanes).
    Lanes L_col[3] = {}, dF_col[3] = {};
    Real gws[27][3];  // weight gradients, reused by the force scatter below
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) {
        const Node* row = &nodes_[node_index(s.base[0] + i, s.base[1] + j, s.base[2])];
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
    if (carries_q_) store_heat_flux_convection(p, mat, Lpred, heat_coeffs);
    Real rho_pred;
    if (!density_from_J) {
      // The force takes the density at x~ by the grid's motion, rho~ = rho_n det(dx_n / dx~) (eos.hpp);
      // the continuity step itself follows in G2P, with the rate at the velocity of the step
      // (docs/derivations.md, "Continuity with the motion").
      rho_pred = density_at_prediction(particles.density[p], dF);
      if (initializing_) particles.density_rate[p] = -particles.density[p] * (Lpred(0, 0) + Lpred(1, 1) + Lpred(2, 2));
    } else {
      // J~ = det((I + dF) F_n) = det(I + dF) J_n: fluids need only the volume ratio of F~.
      rho_pred = mat.eos.rho0 / (det3(identity3() + dF) * particles.J[p]);
    }
    Real pressure = params.smooth_pressure ? pressure_smooth_[p] : tait_pressure(mat.eos, rho_pred);
    const Sym3 D = sym_part(Lpred);
    const ViscosityParams visc = predicted_viscosity(mat, T_pred, D);
    const Sym3 sl = local_viscous_stress(visc, D);
    Sym3 snl = zero_sym();
    if (has_nonlocal_stress(visc)) {
      Sym3 s_n, r_n;
      for (int c = 0; c < 6; ++c) {
        s_n.s[c] = particles.sigma_nl[6 * p + c];
        r_n.s[c] = particles.sigma_nl_rate[6 * p + c];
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
        particles.sigma_nl[6 * p + c] = s_n.s[c];
        particles.sigma_nl_rate[6 * p + c] = r_n.s[c];
      }
    }
    // Cauchy stress at t_{n+W1} (eqs. 15, 35): fluid -p I + sigma_L + sigma_NL, or the neo-Hookean
    // solid G J~^(-5/3) B~' - p I from F~ = (I + dF) F_n (eq. 32). sigma_l keeps the deviatoric part
    // that acts (for the outputs).
    const Sym3 dev = solid ? neo_hookean_deviatoric(matmul(identity3() + dF, F_of(p)), mat.thermal.shear_modulus)
                           : sl;
    Real normal[3];  // sec. 5.4: a free-surface particle's pressure from the zero normal traction
    if (surface_pressure && !solid && surface_normal(s, normal)) pressure = normal_stress_pressure(sl + snl, normal);
    for (int c = 0; c < 6; ++c) particles.sigma_l[6 * p + c] = dev.s[c];
    particles.pressure[p] = pressure;
    // Force f_i = -sum_p V_p sigma grad w with V_p = m_p / rho~_p.
    Sym3 sigma = solid ? dev : sl + snl;
    sigma.s[0] -= pressure;
    sigma.s[1] -= pressure;
    sigma.s[2] -= pressure;
    const Real vol = particles.mass[p] / rho_pred;  // = V0 J~ when the density comes from J
    // Viscous dissipation heats the liquid; the pressure's work is the EOS's (reversible) and the
    // neo-Hookean solid's is stored, so neither is a heat source.
    if (heat_ && params.viscous_heating) viscous_power_[p] = solid ? Real(0) : vol * ddot(sl + snl, D);
    Lanes vs_col[3];  // the columns of -V_p sigma, expanded once outside the stencil loop
    for (int c = 0; c < 3; ++c)
      vs_col[c] = Lanes{-vol * sym_at(sigma, 0, c), -vol * sym_at(sigma, 1, c), -vol * sym_at(sigma, 2, c), 0};
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) {
        Node* row = &nodes_[node_index(s.base[0] + i, s.base[1] + j, s.base[2])];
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
void Solver::mark_free_surface_nodes() {
  surface_node_.resize(nodes_.size());
  for_each_active_node([&](size_t i, Node& n) {
    surface_node_[i] = n.m > 0 && on_free_surface(i, [&](size_t nb) { return nodes_[nb].m > 0; });
  });
}

// A particle whose stencil holds a free-surface node is on the free surface; its normal is the gradient
// of the nodal mass there, sum_i m_i grad w_ip (inward; eq. 29 is even in n).
bool Solver::surface_normal(const Stencil& s, Real normal[3]) const {
  bool surface = false;
  normal[0] = normal[1] = normal[2] = 0;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      for (int k = 0; k < 3; ++k) {
        const size_t idx = node_index(s.base[0] + i, s.base[1] + j, s.base[2] + k);
        const Real m = nodes_[idx].m;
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
void Solver::grid_update(Real) {
  PhaseTimer timer(phase_seconds_, kGridUpdate);
  for_each_active_node([&](size_t, Node& n) {
    if (n.m <= 0) return;
    const Real inv_m = 1 / n.m;
    for (int a = 0; a < 3; ++a) n.abar[a] = n.f[a] * inv_m + params.gravity[a];
  });
}

// ---- colliders ----------------------------------------------------------------------------------
Real Collider::sdf(const Real x[3], Real h, Real* normal) const {
  const Real d[3] = {x[0] - t[0], x[1] - t[1], x[2] - t[2]};
  Real p[3];
  for (int a = 0; a < 3; ++a) p[a] = R[a] * d[0] + R[3 + a] * d[1] + R[6 + a] * d[2];  // R^T d
  const Real phi = collider_sdf(geometry, p);
  if (normal) {
    Real nl[3];
    collider_normal(geometry, p, h, nl);
    for (int a = 0; a < 3; ++a) normal[a] = R[3 * a] * nl[0] + R[3 * a + 1] * nl[1] + R[3 * a + 2] * nl[2];
  }
  return phi;
}

void Collider::velocity_at(const Real x[3], Real out[3]) const {
  const Real r[3] = {x[0] - t[0], x[1] - t[1], x[2] - t[2]};
  out[0] = v[0] + omega[1] * r[2] - omega[2] * r[1];
  out[1] = v[1] + omega[2] * r[0] - omega[0] * r[2];
  out[2] = v[2] + omega[0] * r[1] - omega[1] * r[0];
}

size_t Solver::add_collider(Collider c) {
  if (colliders_.size() >= 254) throw std::invalid_argument("at most 254 colliders");
  colliders_.push_back(std::move(c));
  for (Collider& col : colliders_) col.attach_data();  // the vector may have moved them
  collider_of_.resize(nodes_.size());  // zeros: colliders are added before the first step
  return colliders_.size() - 1;
}

void Solver::set_collider_pose(size_t index, const Real R[9], const Real t[3], const Real v[3],
                               const Real omega[3]) {
  if (index >= colliders_.size()) throw std::out_of_range("no collider " + std::to_string(index));
  Collider& c = colliders_[index];
  std::copy(R, R + 9, c.R);
  std::copy(t, t + 3, c.t);
  std::copy(v, v + 3, c.v);
  std::copy(omega, omega + 3, c.omega);
}

// Part of normalize: each node with mass takes the first collider whose solid contains it (phi <= 0).
void Solver::mark_collider_nodes() {
  if (colliders_.empty()) return;
  for_each_active_node([&](size_t i, Node& n) {
    collider_of_[i] = 0;
    if (n.m <= 0) return;
    const Real xi[3] = {node_position(i, 0), node_position(i, 1), node_position(i, 2)};
    for (size_t c = 0; c < colliders_.size(); ++c) {
      const Collider& col = colliders_[c];
      const Real r = std::sqrt((xi[0] - col.t[0]) * (xi[0] - col.t[0]) + (xi[1] - col.t[1]) * (xi[1] - col.t[1]) +
                               (xi[2] - col.t[2]) * (xi[2] - col.t[2]));
      if (r > col.bound_radius + grid_.dx) continue;
      if (col.sdf(xi, 0) <= 0) {
        collider_of_[i] = static_cast<uint8_t>(c + 1);
        return;
      }
    }
  });
}

// Ghost nodes: nodes strictly outside some wall, every such wall sticky or slip, axis-aligned and on a
// node plane (the domain's walls; a ground plane between node planes has none). A ghost holds the
// mirror image of the velocity at the node reflected through those walls: odd in every component for a
// sticky wall (sign -1 each; the reflections compose), odd in the normal component for a slip wall,
// whose ghosts keep their own tangential velocity (sign 0), so that a slip wall exerts no tangential force
// and the tangential momentum stays exact. Setting it to zero instead (the constraint
// at the wall itself) bends the velocity field within 1.5 cells of the wall: a linear shear profile
// is no longer reproduced, the first particles move faster than the wall allows, APIC's C_p there is
// too small, and the error recurs each step, so it acts as a viscosity growing as 1/dt
// (docs/derivations.md, "Walls").
void Solver::find_ghost_nodes() {
  ghost_of_.reset(n_);
  ghosts_.clear();
  const auto outside = [&](const Boundary& w, const int c[3], int& axis, int& plane) {
    axis = -1;
    for (int a = 0; a < 3; ++a)
      if (std::abs(std::abs(w.normal[a]) - 1) < Real(1e-9)) axis = a;
    const Real d = (grid_origin_[0] + c[0] * grid_.dx - w.point[0]) * w.normal[0] +
                   (grid_origin_[1] + c[1] * grid_.dx - w.point[1]) * w.normal[1] +
                   (grid_origin_[2] + c[2] * grid_.dx - w.point[2]) * w.normal[2];
    plane = -1;
    if (axis >= 0) {
      const Real q = (w.point[axis] - grid_origin_[axis]) * inv_dx_;
      if (std::abs(q - std::round(q)) < Real(1e-6)) plane = int(std::lround(q));
    }
    return d < -Real(1e-9) * grid_.dx;
  };
  for (int i = 0; i < n_[0]; ++i)
    for (int j = 0; j < n_[1]; ++j)
      for (int k = 0; k < n_[2]; ++k) {
        const int c[3] = {i, j, k};
        int mirror[3] = {i, j, k};
        Real sign[3] = {1, 1, 1};
        bool any = false, ok = true, sticky = false;
        for (const Boundary& w : boundaries_) {
          int axis, plane;
          if (!outside(w, c, axis, plane)) continue;
          any = true;
          if (w.type == kContactSeparate || axis < 0 || plane < 0) {
            ok = false;
            break;
          }
          mirror[axis] = 2 * plane - c[axis];
          sticky = sticky || w.type == kContactSticky;
          for (int a = 0; a < 3; ++a)
            if (w.type == kContactSticky || a == axis) sign[a] = -sign[a];
        }
        if (!any || !ok) continue;
        if (!sticky)
          for (int a = 0; a < 3; ++a)
            if (sign[a] > 0) sign[a] = 0;  // tangential to every slip wall here: the ghost's own
        for (int a = 0; a < 3; ++a) ok = ok && mirror[a] >= 0 && mirror[a] < n_[a];
        if (!ok) continue;
        for (const Boundary& w : boundaries_) {  // the image must be inside (or on) every wall
          int axis, plane;
          ok = ok && !outside(w, mirror, axis, plane);
        }
        if (!ok) continue;
        ghosts_.push_back({static_cast<uint32_t>(node_index(mirror[0], mirror[1], mirror[2])), {sign[0], sign[1], sign[2]}});
        ghost_of_.set(node_index(i, j, k), static_cast<uint32_t>(ghosts_.size()));
      }
}

// The velocity (or acceleration) v of node i projected onto what every wall containing it allows.
void Solver::constrain_node(size_t i, bool with_friction, Real v[3]) const {
  const uint16_t set = wall_set_of_[i];
  const uint32_t first = wall_set_start_[set], count = wall_set_start_[set + 1] - first;
  int type[kMaxWallsPerNode];
  Real friction[kMaxWallsPerNode], normals[3 * kMaxWallsPerNode];
  for (uint32_t k = 0; k < count; ++k) {
    const Boundary& w = boundaries_[wall_set_walls_[first + k]];
    type[k] = w.type;
    friction[k] = w.friction;
    for (int a = 0; a < 3; ++a) normals[3 * k + a] = w.normal[a];
  }
  constrain_at_walls(int(count), type, friction, normals, with_friction, v);
}

// ---- phase: walls, ground and colliders ---------------------------------------------------------
// The node's new velocity v^{n+1} = v + l4 dt a + l5 dt (abar - a)/W1L6 is constrained, and abar is
// replaced by the value that produces the constrained velocity, so that every particle update
// (PIC, FLIP, positions) sees the wall. A collider constrains the velocity relative to its own
// velocity at the node, with its outward normal there, after the walls.
void Solver::apply_boundaries(Real dt) {
  PhaseTimer timer(phase_seconds_, kBoundaries);
  if (boundaries_.empty() && colliders_.empty()) return;
  const Gs4Second& g = params.dynamics;
  for_each_active_node([&](size_t i, Node& n) {
    const int b = wall_set_of_[i];
    const int c = colliders_.empty() ? 0 : collider_of_[i];
    if ((b == 0 && c == 0) || n.m <= 0 || ghost_of_[i]) return;
    Real vn[3];
    for (int a = 0; a < 3; ++a)
      vn[a] = n.v[a] + g.l4 * dt * n.a[a] + g.l5 * dt * gs4_acceleration_increment(g, n.abar[a], n.a[a]);
    if (b) constrain_node(i, true, vn);
    if (c) {
      const Collider& col = colliders_[c - 1];
      const Real xi[3] = {node_position(i, 0), node_position(i, 1), node_position(i, 2)};
      Real normal[3], vc[3];
      col.sdf(xi, Real(0.5) * grid_.dx, normal);
      col.velocity_at(xi, vc);
      for (int a = 0; a < 3; ++a) vn[a] -= vc[a];
      contact_velocity(col.type, col.friction, normal, vn);
      for (int a = 0; a < 3; ++a) vn[a] += vc[a];
    }
    for (int a = 0; a < 3; ++a)
      n.abar[a] = n.a[a] + g.W1L6 * (vn[a] - n.v[a] - g.l4 * dt * n.a[a]) / (g.l5 * dt);
  });
  if (ghosts_.empty()) return;
  // Ghosts take the reflected new velocity of their image (final: images are not ghosts).
  for_each_active_node([&](size_t i, Node& n) {
    if (!ghost_of_[i] || n.m <= 0) return;
    const Ghost& gh = ghosts_[ghost_of_[i] - 1];
    const Node& im = nodes_[gh.mirror];
    for (int a = 0; a < 3; ++a) {
      if (gh.sign[a] == 0) continue;  // the ghost's own (unconstrained) tangential velocity
      const Real v_image = im.m > 0 ? im.v[a] + g.l4 * dt * im.a[a] + g.l5 * dt * gs4_acceleration_increment(g, im.abar[a], im.a[a]) : Real(0);
      const Real vn = gh.sign[a] * v_image;
      n.abar[a] = n.a[a] + g.W1L6 * (vn - n.v[a] - g.l4 * dt * n.a[a]) / (g.l5 * dt);
    }
  });
}

// Part of the grid update: each node keeps what G2P gathers, pre-blended so G2P reads few values.
// With the FLIP fraction alpha and the nodal increment da = (abar - a)/W1L6:
//   v <- (1 - alpha) v^{n+1},  a <- (1 - alpha) a^{n+1}   (the PIC parts, eq. 42)
//   f <- u = l1 dt v^n + l2 dt^2 a^n + l3 dt^2 da          (the displacement whose gradient updates F)
void Solver::prepare_transfer_back(Real dt) {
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
  for_each_active_node([&](size_t, Node& n) {
    if (n.m <= 0) return;
    for (int a = 0; a < 3; ++a) {
      const Real da = gs4_acceleration_increment(g, n.abar[a], n.a[a]);
      if (continuity) n.v_density[a] = n.v[a] + c4 * n.a[a] + c5 * da;
      n.f[a] = c1 * n.v[a] + c2 * n.a[a] + c3 * da;
      n.v[a] = pic * (n.v[a] + g.l4 * dt * n.a[a] + g.l5 * dt * da);
      n.a[a] = pic * (n.a[a] + da);
    }
  });
}

namespace {
std::string cells_text(Real cells) {
  char text[32];
  std::snprintf(text, sizeof text, "%.3g", double(cells));
  return text;
}
}  // namespace

// ---- phase: G2P with PIC/FLIP blend, positions and F (eqs. 42-45) ------------------------------
void Solver::g2p(Real dt, StepReport& report) {
  PhaseTimer timer(phase_seconds_, kG2P);
  const Gs4Second& g = params.dynamics;
  const Real alpha = flip_fraction();
  const bool apic = params.transfer == kTransferApic;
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
    Lanes gv = {}, ga = {}, gabar = {}, dF_col[3] = {};  // sums of w v, w a, w abar; dF by column
    Real gu[3] = {0, 0, 0};
    Mat3 B = zero3();                // B = sum w v_i^{n+1} (x_i - x~_p)^T (APIC)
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
            for (int r = 0; r < 3; ++r) {
              gu[r] += w * n.f[r];
              const Real wv = w * n.v[r];
              B(r, 0) += wv * off[0][i];
              B(r, 1) += wv * off[1][j];
              B(r, 2) += wv * off[2][k];
            }
          }
        }
      }
    Mat3 dF;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) dF(r, c) = dF_col[c][r];
    if (apic) {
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
      const Real da = gs4_acceleration_increment(g, gabar[r], acc[r]);
      // eq. 45 on the particle's state; APIC moves the particle with the grid's displacement (the one
      // whose gradient updates F), the G2P of eq. 45's nodal terms (docs/derivations.md, "APIC").
      const Real move = apic ? gu[r] : c1 * v[r] + c2 * acc[r] + c3 * da;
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
void Solver::g2p_heat(size_t p, const Stencil& s, const HeatStepCoeffs& c) {
  const HeatGrid& h = *heat_;
  const ThermalMaterial& tm = materials_[particles.material[p]].thermal;
  const Real alpha = params.heat_flip;
  Real& Tp = particles.T[p];
  if (latent_) {
    const Real vol = grid_.dx * grid_.dx * grid_.dx;
    Real power = 0, H_pic = 0, dH = 0, w_fixed = 0, H_fixed = 0;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j)
        for (int k = 0; k < 3; ++k) {
          const size_t idx = node_index(s.base[0] + i, s.base[1] + j, s.base[2] + k);
          const Real w = s.w[0][i] * s.w[1][j] * s.w[2][k];
          if (h.fixed[idx]) {
            w_fixed += w;
            H_fixed += w * enthalpy(tm, h.T[idx]);
          } else if (h.active[idx]) {  // an empty node (weight 0 at the stencil's edge) has no mass
            power += w * h.rho_c[idx] * vol * h.T_rate[idx] / node_m_[idx];
            H_pic += w * node_H_[idx];
            dH += w * node_dH_[idx];
          }
        }
    const Real H = H_fixed + (1 - alpha) * H_pic + alpha * ((1 - w_fixed) * enthalpy(tm, Tp) + dH);
    Tp = temperature_of_enthalpy(tm, H);
    particles.T_rate[p] = power / effective_heat_capacity(tm, Tp);
  } else {
    // The particle's own GS4-I step of dT_p/dt = G2P(rbar) (docs/derivations.md, "Temperature on the
    // particles"): rbar_i = T'_i + W1L6 dT'_i is the nodal right-hand side the solve balanced, and the
    // particle's rate increment is (G2P(rbar) - T'_p) / W1L6, as for the acceleration. The shares of
    // fixed-temperature nodes take their temperature (walls and colliders hold it).
    Real T = 0, rate = 0, rbar = 0, w_fixed = 0, T_fixed = 0;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j)
        for (int k = 0; k < 3; ++k) {
          const size_t idx = node_index(s.base[0] + i, s.base[1] + j, s.base[2] + k);
          const Real w = s.w[0][i] * s.w[1][j] * s.w[2][k];
          T += w * h.T[idx];
          rate += w * h.T_rate[idx];
          if (h.fixed[idx]) {
            w_fixed += w;
            T_fixed += w * h.T[idx];
          } else {
            rbar += w * (heat_rate0_[idx] + c.rate * (h.T_rate[idx] - heat_rate0_[idx]) - heat_defect_[idx]);
          }
        }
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
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j)
        for (int k = 0; k < 3; ++k) {
          const size_t fi = 3 * node_index(f.base[0] + i, f.base[1] + j, f.base[2] + k) + d;
          const Real w = f.w[0][i] * f.w[1][j] * f.w[2][k];
          q += w * h.q[fi];
          qr += w * h.q_rate[fi];
          dq += w * (h.q[fi] - heat_q0_[fi]);
        }
    const Real convect = tau > 0 ? tau * q_convect_[3 * p + d] / heat_q_denominator(c, tau) : 0;
    Real& qp = particles.q_nl[3 * p + d];
    qp = (1 - alpha) * q + alpha * (qp + dq) + c.l5dt * convect;
    particles.q_nl_rate[3 * p + d] = qr + convect;
  }
}

// ---- phase: keep particles inside the domain; count the clamps ---------------------------------
void Solver::clamp_to_domain(StepReport& report) {
  PhaseTimer timer(phase_seconds_, kCollide);
  const size_t np = particles.size();
  int64_t clamped = 0;
#pragma omp parallel for schedule(dynamic, kParticleChunk) reduction(+ : clamped)
  for (int64_t p = 0; p < int64_t(np); ++p) {
    bool moved = false;
    for (int a = 0; a < 3; ++a) {
      Real& x = particles.x[3 * p + a];
      const Real lo = grid_.origin[a], hi = grid_.origin[a] + grid_.size[a];
      if (x < lo || x > hi) {
        x = std::min(std::max(x, lo), hi);
        Real& v = particles.v[3 * p + a];
        if ((x == lo && v < 0) || (x == hi && v > 0)) v = 0;
        moved = true;
      }
    }
    clamped += moved;
  }
  report.clamped = clamped;
}

// Part of collide: a particle that ended inside a collider goes to its surface along the normal, and
// its velocity relative to the solid loses what points into it (sticky: takes the solid's velocity).
int64_t Solver::push_out_of_colliders() {
  if (colliders_.empty()) return 0;
  PhaseTimer timer(phase_seconds_, kCollide);
  const int64_t np = int64_t(particles.size());
  int64_t pushed = 0;
#pragma omp parallel for schedule(dynamic, kParticleChunk) reduction(+ : pushed)
  for (int64_t p = 0; p < np; ++p) {
    Real* x = &particles.x[3 * p];
    for (const Collider& col : colliders_) {
      const Real r2 = (x[0] - col.t[0]) * (x[0] - col.t[0]) + (x[1] - col.t[1]) * (x[1] - col.t[1]) +
                      (x[2] - col.t[2]) * (x[2] - col.t[2]);
      if (r2 > col.bound_radius * col.bound_radius) continue;
      const Real phi = col.sdf(x, 0);
      if (!(phi < 0)) continue;
      Real normal[3];  // six more field evaluations, paid only by particles inside
      col.sdf(x, Real(0.5) * grid_.dx, normal);
      for (int a = 0; a < 3; ++a) x[a] -= phi * normal[a];
      Real vc[3], vrel[3];
      col.velocity_at(x, vc);
      for (int a = 0; a < 3; ++a) vrel[a] = particles.v[3 * p + a] - vc[a];
      contact_velocity(col.type, col.friction, normal, vrel);
      for (int a = 0; a < 3; ++a) particles.v[3 * p + a] = vc[a] + vrel[a];
      ++pushed;
    }
  }
  return pushed;
}

// Consistent initial rates ("acceleration from equilibrium"): a_0 = f(x_0)/m + g interpolated to
// the particles (with the walls' constraints), sigma_NL'_0 and rho'_0 from the initial velocity field.
// Without this, GS4 starts from a_0 = 0 and the first steps carry an O(1) acceleration error.
StepReport Solver::initialize_rates() {
  StepReport report;
  if (particles.size() == 0) return report;
  initializing_ = true;
  predict(0);
  sort_by_block();
  p2g(0);
  normalize_grid(0);
  if (params.smooth_pressure) smooth_pressures(0);
  mark_collider_nodes();
  if (params.wall_ghosts) constrain_collider_state(0);
  stress_and_force(0, report);
  initializing_ = false;
  if (!report.ok) return report;
  for_each_active_node([&](size_t i, Node& n) {
    if (n.m <= 0) return;
    Real acc[3];
    for (int a = 0; a < 3; ++a) acc[a] = n.f[a] / n.m + params.gravity[a];
    // The contacts constrain the acceleration as they do velocities (without friction; a collider's
    // own acceleration is taken as zero at the start).
    if (wall_set_of_[i] && !ghost_of_[i]) constrain_node(i, false, acc);
    if (const int c = colliders_.empty() ? 0 : collider_of_[i]) {
      const Real xi[3] = {node_position(i, 0), node_position(i, 1), node_position(i, 2)};
      Real normal[3];
      colliders_[c - 1].sdf(xi, Real(0.5) * grid_.dx, normal);
      contact_velocity(colliders_[c - 1].type, 0, normal, acc);
    }
    for (int a = 0; a < 3; ++a) n.abar[a] = acc[a];
  });
  if (params.scheme == kSchemePartitioned) {  // partitioned_step.cpp: the pressure's part of v_0 and a_0
    partitioned_initial_projection(report);
    if (!report.ok) return report;
  }
  if (!ghosts_.empty())
    for_each_active_node([&](size_t i, Node& n) {
      if (!ghost_of_[i] || n.m <= 0) return;
      const Ghost& gh = ghosts_[ghost_of_[i] - 1];
      const Node& im = nodes_[gh.mirror];
      for (int a = 0; a < 3; ++a)
        if (gh.sign[a] != 0) n.abar[a] = im.m > 0 ? gh.sign[a] * im.abar[a] : Real(0);
    });
  const int64_t np = int64_t(particles.size());
#pragma omp parallel for schedule(static)
  for (int64_t p = 0; p < np; ++p) {
    const Stencil s = transfer_stencil(p);
    Real acc[3] = {0, 0, 0};
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j)
        for (int k = 0; k < 3; ++k) {
          const Node& n = nodes_[node_index(s.base[0] + i, s.base[1] + j, s.base[2] + k)];
          const Real w = s.w[0][i] * s.w[1][j] * s.w[2][k];
          for (int r = 0; r < 3; ++r) acc[r] += w * n.abar[r];
        }
    for (int r = 0; r < 3; ++r) particles.a[3 * p + r] = acc[r];
  }
  if (heat_) {  // T'_0 = the grid's consistent rate, interpolated (the PIC part of eq. 42)
    p2g_heat_source();
    heat_grid_from_particles();
    heat_->init_rates();
#pragma omp parallel for schedule(static)
    for (int64_t p = 0; p < np; ++p) {
      const Stencil s = transfer_stencil(p);
      Real rate = 0;  // latent heat: the power per unit mass over c_eff, as in g2p_heat
      for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j)
          for (int k = 0; k < 3; ++k) {
            const size_t idx = node_index(s.base[0] + i, s.base[1] + j, s.base[2] + k);
            const Real w = s.w[0][i] * s.w[1][j] * s.w[2][k];
            if (!latent_)
              rate += w * heat_->T_rate[idx];
            else if (!heat_->fixed[idx] && heat_->active[idx])
              rate += w * heat_->rho_c[idx] * heat_->T_rate[idx] / node_m_[idx];
          }
      const ThermalMaterial& tm = materials_[particles.material[p]].thermal;
      const Real vol = grid_.dx * grid_.dx * grid_.dx;
      particles.T_rate[p] = latent_ ? rate * vol / effective_heat_capacity(tm, particles.T[p]) : rate;
      if (!carries_q_) continue;
      for (int d = 0; d < 3; ++d) {  // q'_0 = the grid's relaxation rate + the upper-convected L q_0
        const Stencil f = transfer_stencil(p, d);
        Real qr = 0;
        for (int i = 0; i < 3; ++i)
          for (int j = 0; j < 3; ++j)
            for (int k = 0; k < 3; ++k)
              qr += f.w[0][i] * f.w[1][j] * f.w[2][k] *
                    heat_->q_rate[3 * node_index(f.base[0] + i, f.base[1] + j, f.base[2] + k) + d];
        particles.q_nl_rate[3 * p + d] = qr + q_convect_[3 * p + d];
      }
    }
  }
  return report;
}

namespace {
// to = from in chunks over the threads: one thread does not saturate the memory bandwidth a copy is bound by.
struct ParallelCopy {
  template <class T>
  void operator()(std::vector<T>& from, std::vector<T>& to) const {
    to.resize(from.size());
    constexpr int64_t kChunk = int64_t(1) << 15;
    const int64_t n = int64_t(from.size()), chunks = (n + kChunk - 1) / kChunk;
#pragma omp parallel for schedule(dynamic, 1)
    for (int64_t c = 0; c < chunks; ++c)
      std::memcpy(to.data() + c * kChunk, from.data() + c * kChunk, size_t(std::min(kChunk, n - c * kChunk)) * sizeof(T));
  }
};
constexpr ParallelCopy parallel_copy{};
}  // namespace

// Every array some phase of this solver's step can write: to = from for the backup, the other way round
// for the restore. A new phase that writes another particle array must add it here (the transactional
// tests compare every array after a failed step).
template <class Body>
void Solver::for_each_step_array(Particles& from, Particles& to, Body&& body) const {
  body(from.x, to.x);
  body(from.v, to.v);
  body(from.a, to.a);
  if (particles.carries_F) body(from.F, to.F);
  body(from.J, to.J);
  body(from.density, to.density);
  body(from.density_rate, to.density_rate);
  body(from.sigma_l, to.sigma_l);
  body(from.pressure, to.pressure);
  if (nonlocal_stress_) {
    body(from.sigma_nl, to.sigma_nl);
    body(from.sigma_nl_rate, to.sigma_nl_rate);
  }
  if (params.transfer == kTransferApic) body(from.C, to.C);
  if (heat_) {
    body(from.T, to.T);
    body(from.T_rate, to.T_rate);
  }
  if (carries_q_) {
    body(from.q_nl, to.q_nl);
    body(from.q_nl_rate, to.q_nl_rate);
  }
}

// A step commits only if it succeeds. The phases write the particle arrays in place (sigma_NL in the stress
// phase, before the heat solve or G2P can fail; G2P itself), so the arrays are copied first
// and copied back on failure (docs/derivations.md, "Transactional steps").
StepReport Solver::step(Real dt) {
  if (!(dt > 0) || !std::isfinite(dt)) throw std::invalid_argument("time step must be positive and finite");
  if (particles.size() == 0) return StepReport{};
  reordered_ = false;
  if (steps % kReorderInterval == 0) reorder_by_block();
  if (transactional_) {
    PhaseTimer timer(phase_seconds_, kBackup);
    for_each_step_array(particles, backup_, parallel_copy);
    backup_steps_ = steps;
  }
  StepReport report = advance(dt);
  if (report.ok && report.max_speed > speed_limit) {
    report.ok = false;
    Real fastest = -1;
    for (size_t p = 0; p < particles.size(); ++p) {
      const Real* v = &particles.v[3 * p];
      const Real s2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
      if (s2 > fastest) fastest = s2, report.particle = int64_t(p);
    }
    report.quantity = "speed " + std::to_string(report.max_speed) + " m/s (above the runaway limit " +
                      std::to_string(speed_limit) + " m/s)";
  }
  if (!report.ok && transactional_) {
    // The step may have begun with a reorder, which undo_step reverses: the failing particle's index after it.
    const int64_t failed_id =
        report.particle >= 0 && size_t(report.particle) < particles.size() ? particles.id[size_t(report.particle)] : -1;
    undo_step();
    report.particle = -1;
    for (size_t p = 0; failed_id >= 0 && p < particles.size(); ++p)
      if (particles.id[p] == failed_id) report.particle = int64_t(p);
  }
  return report;
}

void Solver::undo_step() {
  if (!transactional_)
    throw std::logic_error("undo_step: the solver is not transactional (it keeps no backup): the caller restores "
                           "the state (Simulation: undo = \"replay\")");
  if (backup_steps_ < 0) throw std::logic_error("undo_step: no step to take back");
  for_each_step_array(backup_, particles, parallel_copy);
  if (reordered_) {  // the inverse of the step's reorder: the memory order from before the call
    order_.resize(reorder_.size());
    for (size_t q = 0; q < reorder_.size(); ++q) order_[reorder_[q]] = static_cast<uint32_t>(q);
    particles.permute(order_, reorder_scratch());
    reordered_ = false;
  }
  steps = backup_steps_;
  backup_steps_ = -1;
}

void Solver::set_transactional(bool on) {
  transactional_ = on;
  if (on) return;  // the backup is taken by the next step
  backup_ = Particles{};  // the memory itself, not only the sizes
  std::vector<uint32_t>().swap(reorder_);
  backup_steps_ = -1;
  reordered_ = false;
}

// Memory order = block order keeps the scatter/gather loops streaming through memory. Done at the start
// of a step, before the backup, from the positions x_n, with the backup's largest buffer (free then) as
// the scratch; a step that fails or is taken back (undo_step) permutes back with the inverse, and a
// resumed run reorders at the same steps as an uninterrupted one.
void Solver::reorder_by_block() {
  predict(0);  // x~ = x_n
  sort_by_block();
  PhaseTimer timer(phase_seconds_, kSort);
  particles.permute(order_, reorder_scratch());
  if (!transactional_) return;  // nothing to undo
  reorder_.swap(order_);
  order_.resize(reorder_.size());
  reordered_ = true;
}

std::vector<Real>& Solver::reorder_scratch() {
  if (!transactional_) return x_pred_;
  const Particles& p = particles;
  std::vector<Real>& widest = p.carries_C ? backup_.C : p.carries_F ? backup_.F : p.carries_sigma_nl ? backup_.sigma_nl : backup_.x;
  widest.resize(p.carries_C ? p.C.size() : p.carries_F ? p.F.size() : p.carries_sigma_nl ? p.sigma_nl.size() : p.x.size());
  return widest;
}

StepReport Solver::advance(Real dt) {
  StepReport report;
  predict(dt);
  sort_by_block();
  ++steps;
  p2g(dt);
  normalize_grid(dt);
  if (params.smooth_pressure) smooth_pressures(dt);
  mark_collider_nodes();
  if (params.wall_ghosts) constrain_collider_state(dt);
  // implicit_step.cpp, partitioned_step.cpp: abar from their solves
  const bool semi_implicit = params.scheme != kSchemeExplicit;
  if (params.scheme == kSchemeSemiImplicit)
    implicit_stress_and_force(dt, report);
  else if (params.scheme == kSchemePartitioned)
    partitioned_stress_and_force(dt, report);
  else
    stress_and_force(dt, report);
  if (!report.ok) return report;
  if (heat_) {
    solve_heat(dt, report);
    if (!report.ok) return report;
  }
  if (!semi_implicit) grid_update(dt);
  apply_boundaries(dt);
  prepare_transfer_back(dt);
  g2p(dt, report);
  if (!report.ok) return report;
  report.pushed = push_out_of_colliders();
  clamp_to_domain(report);
  return report;
}

std::array<Real, 2> Solver::grid_mass_and_volume() {
  const size_t np = particles.size();
  if (np == 0) return {0, 0};
  LazyZeroVector<Real> mass(nodes_.size()), rho_mass(nodes_.size());  // resident where particles are
  // Transfer from the current positions (clamped like a prediction: the API may have moved particles).
  x_pred_.resize(3 * np);
  block_of_.resize(np);
  for (size_t p = 0; p < np; ++p) place_for_transfer(p, &particles.x[3 * p]);
  sort_by_block();
  for_each_block_colored([&](uint32_t p) {
    const Stencil s = transfer_stencil(p);
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j)
        for (int k = 0; k < 3; ++k) {
          const size_t idx = node_index(s.base[0] + i, s.base[1] + j, s.base[2] + k);
          const Real wm = s.w[0][i] * s.w[1][j] * s.w[2][k] * particles.mass[p];
          mass[idx] += wm;
          rho_mass[idx] += wm * particles.density[p];
        }
  });
  Real vol = 0, total = 0;  // summed serially: the same bits for any thread count
  for (int64_t i = 0; i < int64_t(nodes_.size()); ++i) {
    total += mass[i];
    if (mass[i] > 0 && rho_mass[i] > 0) vol += mass[i] * mass[i] / rho_mass[i];
  }
  return {total, vol};
}

int64_t Solver::occupied_nodes() const {
  int64_t count = 0;
  for (const uint32_t b : active_blocks_) for_each_node_of_block(b, [&](size_t idx) { count += nodes_[idx].m > 0; });
  return count;
}

}  // namespace rheompm
