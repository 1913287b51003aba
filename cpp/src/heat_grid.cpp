#include "heat_grid.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace rheompm {

namespace {

std::string node_name(size_t i) { return "node " + std::to_string(i); }

}  // namespace

void HeatGrid::set_nodes(std::vector<int> nodes) {
  const size_t n = size();
  // The row-major order keeps the dot products' sums independent of the layout.
  std::vector<size_t> row_major(nodes.size());
  for (size_t t = 0; t < nodes.size(); ++t) {
    if (nodes[t] < 0 || size_t(nodes[t]) >= n)
      throw std::invalid_argument("set_nodes: node indices must lie in [0, " + std::to_string(n) + ")");
    row_major[t] = id_.row_major(size_t(nodes[t]));
    if (t > 0 && row_major[t] <= row_major[t - 1])
      throw std::invalid_argument("set_nodes: nodes must be listed in increasing row-major order");
  }
  if (Tp_.size() == n) {  // the last system's entries at the last nodes back to 0
    MgLevel& L = mg_.fine();
    for_each_listed(nodes_, [&](size_t i) {
      Tp_[i] = rhs_[i] = x_[i] = L.diag0[i] = L.diag[i] = 0;
      krylov_.r[i] = krylov_.z[i] = krylov_.p[i] = krylov_.Ap[i] = 0;
      L.active[i] = L.fixed[i] = L.free[i] = 0;
      for (int d = 0; d < 3; ++d) keff_[3 * i + d] = qstar_[3 * i + d] = L.w[3 * i + d] = 0;
    });
  }
  nodes_ = std::move(nodes);
  nodes_given_ = true;
  chunk_start_ = listed_dot_chunks(row_major, size_t(n_[0]) * n_[1] * n_[2]);
}

HeatGrid::HeatGrid(int nx, int ny, int nz, Real h, bool empty) : n_{nx, ny, nz}, h_(h), id_(n_, empty) {
  if (nx < 1 || ny < 1 || nz < 1) throw std::invalid_argument("grid dimensions must be >= 1");
  if (!(h > 0)) throw std::invalid_argument("spacing h must be > 0, got " + std::to_string(h));
  const size_t n = size();
  for (NodeReals* v : {&T, &T_rate, &rho_c, &k, &ft, &tau, &fill, &source, &h_conv, &T_amb}) v->resize(n);
  for (NodeReals* v : {&q, &q_rate}) v->resize(3 * n);
  for (NodeFlags* v : {&active, &fixed}) v->resize(n);
  params = gs4_first(Real(0.5), Real(0.5));
  if (empty) {
    set_nodes({});
    return;
  }
  for (NodeReals* v : {&rho_c, &k, &ft, &fill}) std::fill(v->begin(), v->end(), Real(1));
  std::fill(active.begin(), active.end(), uint8_t(1));
  nodes_.resize(n);
  for (size_t i = 0; i < n; ++i) nodes_[i] = int(i);
  chunk_start_.resize((n + size_t(kDotChunk) - 1) / size_t(kDotChunk) + 1);
  for (size_t c = 0; c < chunk_start_.size(); ++c) chunk_start_[c] = std::min(n, c * size_t(kDotChunk));
}

void HeatGrid::validate(Real dt) const {
  if (!(dt > 0) || !std::isfinite(dt)) throw std::invalid_argument("dt must be > 0, got " + std::to_string(dt));
  if (!(params.W2L5 > 0) || !(params.W1L6 > 0))
    throw std::invalid_argument("params: the heat solve needs implicit GS4-I parameters (W1L6 > 0, W2L5 > 0)");
  if (!(tol > 0)) throw std::invalid_argument("tol must be > 0");
  if (max_iter < 1) throw std::invalid_argument("max_iter must be >= 1");
  for (const int node : nodes_) {
    const size_t i = size_t(node);
    if (fixed[i] && !active[i]) throw std::invalid_argument("fixed: " + node_name(i) + " is fixed but not active");
    if (!active[i]) continue;
    if (!(rho_c[i] > 0) || !std::isfinite(rho_c[i]))
      throw std::invalid_argument("rho_c must be > 0 on active nodes, got " + std::to_string(rho_c[i]) + " at " +
                                  node_name(i));
    if (!(k[i] >= 0) || !std::isfinite(k[i]))
      throw std::invalid_argument("k must be >= 0, got " + std::to_string(k[i]) + " at " + node_name(i));
    if (!(ft[i] >= 0 && ft[i] <= 1))
      throw std::invalid_argument("F_T must lie in [0, 1], got " + std::to_string(ft[i]) + " at " + node_name(i));
    if (!(tau[i] >= 0) || !std::isfinite(tau[i]))
      throw std::invalid_argument("tau must be >= 0, got " + std::to_string(tau[i]) + " at " + node_name(i));
    if (!(fill[i] > 0) || !std::isfinite(fill[i]))
      throw std::invalid_argument("fill must be > 0 on active nodes, got " + std::to_string(fill[i]) + " at " +
                                  node_name(i));
    if (!(h_conv[i] >= 0) || !std::isfinite(h_conv[i]))
      throw std::invalid_argument("h_conv must be >= 0, got " + std::to_string(h_conv[i]) + " at " + node_name(i));
  }
}

// Face properties between active nodes i and j: conductivities in series (harmonic mean), F_T and
// tau averaged; the filled share of the face in series too. kf, ftf, tauf are the material's (the
// laws per unit area of material); the face passes fillf times those fluxes.
void HeatGrid::face(size_t i, size_t j, Real& kf, Real& ftf, Real& tauf, Real& fillf) const {
  const Real ks = k[i] + k[j];
  kf = ks > 0 ? 2 * k[i] * k[j] / ks : 0;
  ftf = Real(0.5) * (ft[i] + ft[j]);
  tauf = Real(0.5) * (tau[i] + tau[j]);
  fillf = 2 * fill[i] * fill[j] / (fill[i] + fill[j]);
}

void HeatGrid::init_rates() {
  const GridIndex& id = id_;
  // q_NL on faces with tau = 0 is algebraic: set it; elsewhere its rate follows from the state.
  for_each_listed(nodes_, [&](size_t i) {
    int c[3];
    id.coords(i, c);
    for (int d = 0; d < 3; ++d) {
      const size_t f = 3 * i + d;
      const size_t j = id.up(i, c, d);
      if (c[d] + 1 >= n_[d] || !active[i] || !active[j]) {
        q[f] = q_rate[f] = 0;
        continue;
      }
      Real kf, ftf, tauf, fillf;
      face(i, j, kf, ftf, tauf, fillf);
      const Real nonlocal = -kf * (1 - ftf) * (T[j] - T[i]) / h_;
      if (tauf > 0) {
        q_rate[f] = (nonlocal - q[f]) / tauf;
      } else {
        q[f] = nonlocal;
        q_rate[f] = 0;
      }
    }
  });
  for_each_listed(nodes_, [&](size_t i) {
    if (!active[i] || fixed[i]) {
      T_rate[i] = 0;
      return;
    }
    int c[3];
    id.coords(i, c);
    Real div = 0;
    for (int d = 0; d < 3; ++d) {
      if (c[d] + 1 < n_[d] && active[id.up(i, c, d)]) {
        const size_t j = id.up(i, c, d);
        Real kf, ftf, tauf, fillf;
        face(i, j, kf, ftf, tauf, fillf);
        div += fillf * (-kf * ftf * (T[j] - T[i]) / h_ + q[3 * i + d]);
      }
      if (c[d] > 0 && active[id.down(i, c, d)]) {
        const size_t j = id.down(i, c, d);
        Real kf, ftf, tauf, fillf;
        face(j, i, kf, ftf, tauf, fillf);
        div -= fillf * (-kf * ftf * (T[i] - T[j]) / h_ + q[3 * j + d]);
      }
    }
    T_rate[i] = (source[i] - div / h_ - h_conv[i] / h_ * (T[i] - T_amb[i])) / rho_c[i];
  });
}

// Fine-level system and right-hand side at the current state (see heat.hpp for the formulas).
void HeatGrid::build_fine() {
  const GridIndex& id = id_;
  const size_t n = size();
  MgLevel& L = mg_.fine();
  std::copy(n_, n_ + 3, L.n);
  L.blocked = id_.blocked;
  for (NodeFlags* v : {&L.active, &L.fixed, &L.free}) v->resize(n);
  for (NodeReals* v : {&L.diag0, &L.diag, &Tp_, &rhs_, &x_, &krylov_.r, &krylov_.z, &krylov_.p, &krylov_.Ap})
    v->resize(n);
  for (NodeReals* v : {&L.w, &keff_, &qstar_}) v->resize(3 * n);
  const Real inv_h2 = 1 / (h_ * h_);
  for_each_listed(nodes_, [&](size_t i) {
    L.active[i] = active[i];
    L.fixed[i] = fixed[i];
    L.free[i] = active[i] && !fixed[i];
    if (!L.free[i]) T_rate[i] = 0;
    Tp_[i] = active[i] ? heat_predict(c_, T[i], T_rate[i]) : 0;
    L.diag0[i] = active[i] ? rho_c[i] * c_.rate + c_.b * h_conv[i] / h_ : 0;
    int c[3];
    id.coords(i, c);
    for (int d = 0; d < 3; ++d) {
      const size_t f = 3 * i + d;
      const size_t j = id.up(i, c, d);
      if (c[d] + 1 >= n_[d] || !active[i] || !active[j]) {
        q[f] = q_rate[f] = keff_[f] = qstar_[f] = L.w[f] = 0;
        continue;
      }
      Real kf, ftf, tauf, fillf;
      face(i, j, kf, ftf, tauf, fillf);
      // keff_ and qstar_ are per unit face area (the fill folded in); q itself stays the material's.
      keff_[f] = fillf * heat_effective_conductivity(c_, kf, ftf, tauf);
      qstar_[f] = fillf * heat_q_history(c_, tauf, heat_predict(c_, q[f], q_rate[f]), q_rate[f]);
      L.w[f] = c_.b * keff_[f] * inv_h2;
    }
  });
  for_each_listed(nodes_, [&](size_t i) {
    int c[3];
    id.coords(i, c);
    Real dg = L.diag0[i], div = 0;
    for (int d = 0; d < 3; ++d) {
      if (c[d] + 1 < n_[d]) {
        const size_t f = 3 * i + d, j = id.up(i, c, d);
        dg += L.w[f];
        div += -keff_[f] * (Tp_[j] - Tp_[i]) / h_ + qstar_[f];
      }
      if (c[d] > 0) {
        const size_t j = id.down(i, c, d), f = 3 * j + d;
        dg += L.w[f];
        div -= -keff_[f] * (Tp_[i] - Tp_[j]) / h_ + qstar_[f];
      }
    }
    L.diag[i] = dg;
    rhs_[i] = L.free[i] ? -rho_c[i] * T_rate[i] + source[i] - div / h_ - h_conv[i] / h_ * (Tp_[i] - T_amb[i]) : 0;
  });
}

void HeatGrid::prepare(Real dt) {
  validate(dt);
  c_ = heat_step_coeffs(params, dt);
  build_fine();
  if (nodes_given_) mg_.set_fine_nodes(nodes_);
  mg_.build();
}

NodeReals HeatGrid::apply(const NodeReals& x) {
  if (mg_.empty()) throw std::invalid_argument("apply: call prepare(dt) or step(dt) first");
  if (x.size() != size()) throw std::invalid_argument("x must have one value per node");
  NodeReals y(size());
  mg_.apply_fine(x, y);
  return y;
}

KrylovInfo HeatGrid::solve(const NodeReals& b, NodeReals& x, bool warm_start) {
  if (mg_.empty()) throw std::invalid_argument("solve: call prepare(dt) or step(dt) first");
  if (b.size() != size()) throw std::invalid_argument("b must have one value per node");
  NodeReals b_free;
  lazy_zero_reset(b_free, size());
  const MgLevel& L = mg_.fine();
  for_each_listed(nodes_, [&](size_t i) { b_free[i] = L.free[i] ? b[i] : 0; });
  return solve_free(b_free, x, warm_start);
}

// The CG of krylov.hpp on the listed nodes, preconditioned by one V-cycle; converged at ||r|| <= tol ||b||.
KrylovInfo HeatGrid::solve_free(const NodeReals& b, NodeReals& x, bool warm_start) {
  const ListedSpace nodes = space();
  residual_history.clear();
  const Real bnorm = std::sqrt(nodes.dot(b, b));
  if (x.size() != size()) {
    lazy_zero_reset(x, size());
    warm_start = false;
  }
  if (bnorm == 0) {
    nodes.for_each([&](size_t i) { x[i] = 0; });
    return {};
  }
  KrylovControl control;
  control.tol = tol;
  control.max_iter = max_iter;
  control.reference = bnorm;
  control.zero_guess = !warm_start;
  control.true_residual = true;
  control.history = &residual_history;
  const auto apply_A = [&](const NodeReals& v, NodeReals& y) { mg_.apply_fine(v, y); };
  const auto precondition = [&](const NodeReals& r, NodeReals& z) { mg_.precondition(r, z); };
  return pcg(nodes, apply_A, precondition, b, x, control, krylov_);
}

KrylovInfo HeatGrid::step(Real dt) {
  prepare(dt);
  const KrylovInfo info = solve_free(rhs_, x_, false);
  update_state();
  return info;
}

KrylovInfo HeatGrid::step_again(const NodeReals& extra_rhs) {
  if (mg_.empty() || x_.size() != size()) throw std::invalid_argument("step_again: call step(dt) first");
  if (extra_rhs.size() != size()) throw std::invalid_argument("extra_rhs must have one value per node");
  for_each_listed(nodes_, [&](size_t i) {
    if (mg_.fine().free[i]) rhs_[i] += extra_rhs[i];
  });
  const KrylovInfo info = solve_free(rhs_, x_, true);
  update_state();
  return info;
}

void HeatGrid::update_state() {
  const NodeReals& x = x_;
  NodeReals& dT = mg_.fine().tmp;  // reused: the V-cycles are done once solve() returns
  const GridIndex& id = id_;
  // The rate increment actually applied adds r / (rho c W1L6): it is then the flux-form balance
  // rho c W1L6 dT' = rhs - (conduction and convective terms of x), so sum(rho c dT') telescopes and
  // insulated grids conserve heat to round-off whatever the solver tolerance.
  mg_.apply_fine(x, dT);
  for_each_listed(nodes_, [&](size_t i) {
    if (!mg_.fine().free[i]) return;
    const Real d = x[i] + (rhs_[i] - dT[i]) / (rho_c[i] * c_.rate);
    heat_update(c_, T[i], T_rate[i], d);
  });
  // The q_NL update takes T~ = T^p + b dT' from the solved increment (its fluxes are the ones the
  // solve balanced).
  for_each_listed(nodes_, [&](size_t i) {
    int c[3];
    id.coords(i, c);
    for (int d = 0; d < 3; ++d) {
      const size_t f = 3 * i + d;
      if (c[d] + 1 >= n_[d] || !active[i] || !active[id.up(i, c, d)]) continue;
      const size_t j = id.up(i, c, d);
      Real kf, ftf, tauf, fillf;
      face(i, j, kf, ftf, tauf, fillf);
      const Real T_j = Tp_[j] + c_.b * x[j], T_i = Tp_[i] + c_.b * x[i];
      const Real nonlocal = -kf * (1 - ftf) * (T_j - T_i) / h_;
      const Real dq = heat_q_rate_increment(c_, tauf, nonlocal, heat_predict(c_, q[f], q_rate[f]), q_rate[f]);
      heat_update(c_, q[f], q_rate[f], dq);
    }
  });
}

Real HeatGrid::total_heat() const {
  Real s = 0;
  for (const int i : nodes_)
    if (active[i]) s += rho_c[i] * T[i];
  return s * h_ * h_ * h_;
}

}  // namespace rheompm
