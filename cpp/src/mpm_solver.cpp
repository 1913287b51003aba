// The Solver: the state's construction (MpmState: the grid, its walls and the arrays a scene carries), the
// block sort, and the step as a transaction over the scheme's stepper (Solver::step: a backup or none,
// the stepper's phases, the undo); the consistent initial rates.
// Where each scheme's step is, as its list of named phases: explicit_step.cpp (explicit GS4 and symplectic
// Euler), implicit_step.cpp (semi-implicit BE / GS4), partitioned_step.cpp (partitioned GS4); the phases
// they share: transfers.cpp (predict, P2G, normalize, G2P), grid_constraints.cpp (walls, ghosts,
// colliders, clamp and collide), heat_coupling.cpp (the heat solve).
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
#include "solver_internal.hpp"

namespace rheompm {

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

const std::vector<std::string>& MpmState::phase_names() {
  static const std::vector<std::string> names = {"backup", "predict", "sort", "p2g", "normalize", "stress",
                                                 "heat_solve", "grid_update", "boundaries", "g2p", "collide"};
  return names;
}

MpmState::MpmState(const GridSpec& grid, const SolverParams& p, std::vector<Material> materials,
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
    heat_ = std::make_unique<HeatGrid>(n_[0], n_[1], n_[2], grid.dx, true);  // inactive until P2G reaches a node
    heat_->params = params.heat;
    heat_->tol = params.heat_tol;
    heat_->max_iter = params.heat_max_iter;
    for (const Boundary& b : boundaries_) walls_convect_ = walls_convect_ || b.h_conv > 0;
    for (const Material& m : materials_) carries_q_ = carries_q_ || (m.thermal.tau > 0 && m.thermal.ft < 1);
    for (const Material& m : materials_) latent_ = latent_ || m.thermal.latent_heat > 0;
    if (carries_q_) lazy_zero_reset(face_mc_, heat_->q.size());
    if (latent_)
      for (NodeReals* v : {&node_m_, &node_H_, &node_r_, &node_dH_}) lazy_zero_reset(*v, heat_->size());
  }
  particles.carries_F = false;
  for (const Material& m : materials_) particles.carries_F = particles.carries_F || (heat_ && m.thermal.has_solid);
  particles.carries_C = params.transfer == kTransferApic;
  particles.carries_sigma_nl = nonlocal_stress_;
  particles.carries_T = params.thermal;
  particles.carries_q_nl = carries_q_;
}

void MpmState::reset_timers() { std::fill(phase_seconds_.begin(), phase_seconds_.end(), 0.0); }

// ---- phase: counting sort of particles by block (stable, so the order is deterministic) -------
void MpmState::sort_by_block() {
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

// Consistent initial rates ("acceleration from equilibrium"): a_0 = f(x_0)/m + g interpolated to
// the particles (with the walls' constraints), sigma_NL'_0 and rho'_0 from the initial velocity field.
// Without this, GS4 starts from a_0 = 0 and the first steps carry an O(1) acceleration error.
StepReport Solver::initialize_rates() {
  StepReport report;
  if (particles.size() == 0) return report;
  grid_from_particles(0);
  explicit_.initial_force(report);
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
  stepper().initialize(report);  // the partitioned scheme: the pressure's part of v_0 and a_0
  if (!report.ok) return report;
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
      for_each_heat_corner(s, [&](size_t idx, Real w) {
        if (!latent_)
          rate += w * heat_->T_rate[idx];
        else if (!heat_->fixed[idx] && heat_->active[idx])
          rate += w * heat_->rho_c[idx] * heat_->T_rate[idx] / node_m_[idx];
      });
      const ThermalMaterial& tm = materials_[particles.material[p]].thermal;
      const Real vol = grid_.dx * grid_.dx * grid_.dx;
      particles.T_rate[p] = latent_ ? rate * vol / effective_heat_capacity(tm, particles.T[p]) : rate;
      if (!carries_q_) continue;
      for (int d = 0; d < 3; ++d) {  // q'_0 = the grid's relaxation rate + the upper-convected L q_0
        const Stencil f = transfer_stencil(p, d);
        Real qr = 0;
        for_each_heat_corner(f, [&](size_t slot, Real w) { qr += w * heat_->q_rate[3 * slot + d]; });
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
  ++steps;
  stepper().advance(dt, report);
  return report;
}

Stepper& Solver::stepper() {
  if (stepper_scheme_ != params.scheme) {
    if (params.scheme == kSchemeSemiImplicit)
      stepper_ = std::make_unique<SemiImplicitStepper>(*this);
    else if (params.scheme == kSchemePartitioned)
      stepper_ = std::make_unique<PartitionedGs4Stepper>(*this);
    else
      stepper_.reset();
    stepper_scheme_ = params.scheme;
  }
  return stepper_ ? *stepper_ : explicit_;
}

std::array<Real, 2> MpmState::grid_mass_and_volume() {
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

int64_t MpmState::occupied_nodes() const {
  int64_t count = 0;
  for (const uint32_t b : active_blocks_) for_each_node_of_block(b, [&](size_t idx) { count += nodes_[idx].m > 0; });
  return count;
}

}  // namespace rheompm
