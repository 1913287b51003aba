#include "grid_multigrid.hpp"

#include <algorithm>
#include <cstddef>

namespace rheompm {

namespace {

constexpr int kPreSmooth = 2;         // damped-Jacobi sweeps before and after the coarse correction
constexpr int kBoundarySmooth = 2;    // extra Gauss-Seidel sweeps on the boundary band
constexpr int kCoarsestSweeps = 30;   // symmetric Gauss-Seidel pairs standing in for an exact coarse solve
constexpr int kCoarsestSize = 4;      // stop coarsening once every dimension is at most this
constexpr Real kJacobiOmega = Real(2) / 3;

// Restriction at free coarse node I: the transpose of the prolongation below over the free fine nodes,
// scaled so that the weights sum to 1 (0.375 for the two children, 0.125 for the next fine node out,
// per dimension).
Real restrict_node(const MgLevel& F, const GridIndex& fi, const GridIndex& ci, size_t I, const NodeReals& v) {
  int c[3];
  ci.coords(I, c);
  int lo[3], hi[3];
  for (int d = 0; d < 3; ++d) {
    lo[d] = F.n[d] == 1 ? 0 : std::max(2 * c[d] - 1, 0);
    hi[d] = F.n[d] == 1 ? 1 : std::min(2 * c[d] + 3, F.n[d]);
  }
  Real s = 0;
  for (int a = lo[0]; a < hi[0]; ++a)
    for (int b = lo[1]; b < hi[1]; ++b)
      for (int e = lo[2]; e < hi[2]; ++e) {
        const size_t i = fi(a, b, e);
        if (!F.free[i]) continue;
        const int f[3] = {a, b, e};
        Real wt = 1;
        for (int d = 0; d < 3; ++d)
          if (F.n[d] > 1) wt *= (f[d] == 2 * c[d] || f[d] == 2 * c[d] + 1) ? Real(0.375) : Real(0.125);
        s += wt * v[i];
      }
  return s;
}

// Trilinear (cell-centred) prolongation at fine node i of the coarse values x on the free coarse
// nodes (x == nullptr: of 1, i.e. the row sum of P). Inlined into its passes, as GCC did before the
// block-major layout made GridIndex larger: the multiply-adds it fuses stay as they were (the row-major
// grid keeps its bits; with -ffp-contract=off every layout gives the bits of the old build).
[[gnu::always_inline]] inline Real prolongate_node(const MgLevel& F, const GridIndex& fi, const MgLevel& C, const GridIndex& ci, size_t i,
                    const NodeReals* x) {
  int f[3];
  fi.coords(i, f);
  int I0[3], I1[3];
  Real w1[3];
  for (int d = 0; d < 3; ++d) {
    I0[d] = f[d] / 2;
    I1[d] = F.n[d] == 1 ? -1 : (f[d] % 2 == 0 ? I0[d] - 1 : I0[d] + 1);
    if (I1[d] >= C.n[d]) I1[d] = -1;
    w1[d] = F.n[d] == 1 ? Real(1) : Real(0.75);
  }
  Real s = 0;
  for (int m = 0; m < 8; ++m) {
    int cc[3];
    Real wt = 1;
    bool ok = true;
    for (int d = 0; d < 3; ++d) {
      const bool other = (m >> d) & 1;
      if (other) {
        if (I1[d] < 0) {
          ok = false;
          break;
        }
        cc[d] = I1[d];
        wt *= Real(0.25);
      } else {
        cc[d] = I0[d];
        wt *= w1[d];
      }
    }
    if (!ok) continue;
    const size_t I = ci(cc[0], cc[1], cc[2]);
    if (C.free[I]) s += wt * (x ? (*x)[I] : Real(1));
  }
  return s;
}

// (A x)_i at free node i.
Real apply_node(const MgLevel& L, const GridIndex& id, size_t i, const NodeReals& x) {
  int c[3];
  id.coords(i, c);
  Real s = L.diag[i] * x[i];
  for (int d = 0; d < 3; ++d) {
    if (c[d] + 1 < L.n[d]) s -= L.w[3 * i + d] * x[id.up(i, c, d)];
    if (c[d] > 0) {
      const size_t j = id.down(i, c, d);
      s -= L.w[3 * j + d] * x[j];
    }
  }
  return s;
}

Real diagonal_node(const MgLevel& L, const GridIndex& id, size_t i) {
  int c[3];
  id.coords(i, c);
  Real dg = L.diag0[i];
  for (int d = 0; d < 3; ++d) {
    if (c[d] + 1 < L.n[d] && L.active[id.up(i, c, d)]) dg += L.w[3 * i + d];
    if (c[d] > 0) {
      const size_t j = id.down(i, c, d);
      if (L.active[j]) dg += L.w[3 * j + d];
    }
  }
  return dg;
}

// Red-black Gauss-Seidel over L.boundary (its red nodes, c0 + c1 + c2 even, first): a node's
// neighbours all have the other colour, so each colour's updates are independent and run in
// parallel with the same bits for any thread count. forward: red then black; backward: black then
// red, the adjoint sweep (so the V-cycle stays symmetric).
void gauss_seidel(MgLevel& L, size_t red, bool forward) {
  const GridIndex id = L.index();
  const std::vector<int>& nodes = L.boundary;
  const size_t colour_start[3] = {0, red, nodes.size()};
  for (int pass = 0; pass < 2; ++pass) {
    const int colour = forward ? pass : 1 - pass;
    const long lo = long(colour_start[colour]), hi = long(colour_start[colour + 1]);
#pragma omp parallel for schedule(static) if (hi - lo >= kParallelNodes)
    for (long t = lo; t < hi; ++t) {
      const size_t i = size_t(nodes[t]);
      int c[3];
      id.coords(i, c);
      Real s = L.r[i];
      for (int d = 0; d < 3; ++d) {
        if (c[d] + 1 < L.n[d]) s += L.w[3 * i + d] * L.x[id.up(i, c, d)];
        if (c[d] > 0) {
          const size_t j = id.down(i, c, d);
          s += L.w[3 * j + d] * L.x[j];
        }
      }
      L.x[i] = s / L.diag[i];
    }
  }
}

}  // namespace

void GridMultigrid::assemble_diagonal(MgLevel& L) {
  const GridIndex id = L.index();
  const long n = long(L.size());
  L.diag.resize(n);
#pragma omp parallel for schedule(static)
  for (long i = 0; i < n; ++i) L.diag[i] = diagonal_node(L, id, size_t(i));
}

void GridMultigrid::set_fine_nodes(std::vector<int> nodes) {
  MgLevel& L = fine();
  if (nodes_.empty()) nodes_.emplace_back();
  if (L.x.size() == L.size())  // the scratch of the last nodes back to zero (nodes_'s invariant)
    for_each_listed(nodes_[0], [&](size_t i) { L.x[i] = L.r[i] = L.tmp[i] = 0; });
  nodes_[0] = std::move(nodes);
  fine_nodes_given_ = true;
}

// Coarser levels by rediscretization (McAdams et al. 2010): a coarse node is active if any child is,
// fixed if any child is, and the face weight is the mean of the fine faces it covers, times 1/4 for
// the doubled spacing. The non-conduction diagonal (heat capacity, Robin term) is the larger of the
// mean over all 8 children (inactive ones counting zero) and the row-lumped Galerkin value
// sum_i R_Ii diag0_i sum_J P_iJ over the free fine nodes i that the restriction reads. The child mean
// alone let a coarse node over nearly empty children (MPM surface nodes with rho c and fill 1e-6 ..
// 1e-32 of a full node) divide the residual it restricts from its full neighbours by a near-zero
// diagonal: a huge coarse correction, preconditioner eigenvalues up to ~1e30, stalled PCG. Lumping a
// non-negative matrix only raises it in the SPD order (and the max raises it further), so the coarse
// correction cannot overshoot the mass part; the child mean kept where larger saves one iteration at
// dt = 1 (docs/heat.md, "Solver").
void GridMultigrid::build() {
  MgLevel& F = fine();
  const size_t n = F.size();
  nodes_.resize(std::max(nodes_.size(), size_t(1)));
  if (!fine_nodes_given_ && nodes_[0].size() != n) {
    nodes_[0].resize(n);
    for (size_t i = 0; i < n; ++i) nodes_[0][i] = int(i);
  }
  if (F.x.size() != n)
    for (NodeReals* v : {&F.x, &F.r, &F.tmp}) lazy_zero_reset(*v, n);
  size_t l = 0;
  while (true) {
    const int* fn = levels_[l].n;
    if (std::max({fn[0], fn[1], fn[2]}) <= kCoarsestSize) break;
    if (levels_.size() < l + 2) levels_.emplace_back();
    if (nodes_.size() < l + 2) nodes_.emplace_back();
    coarsen(l);
    ++l;
  }
  levels_.resize(l + 1);
  nodes_.resize(l + 1);
  red_.resize(l + 1);
  for (size_t m = 0; m <= l; ++m) find_boundary(m);
}

void GridMultigrid::coarsen(size_t l) {
  MgLevel& F = levels_[l];
  MgLevel& C = levels_[l + 1];
  const std::vector<int>& fine_nodes = nodes_[l];
  std::vector<int>& coarse_nodes = nodes_[l + 1];
  int cn[3];
  for (int d = 0; d < 3; ++d) cn[d] = (F.n[d] + 1) / 2;
  C.blocked = F.blocked;
  const size_t nc = GridIndex(cn, C.blocked).storage();
  if (!std::equal(cn, cn + 3, C.n) || C.active.size() != nc) {
    C.reset(cn);
    for (NodeReals* v : {&C.diag, &C.x, &C.r, &C.tmp}) lazy_zero_reset(*v, nc);
    coarse_nodes.clear();
  } else {  // the last build's nodes back to zero
    for_each_listed(coarse_nodes, [&](size_t I) {
      C.active[I] = C.fixed[I] = C.free[I] = 0;
      C.diag0[I] = C.diag[I] = C.x[I] = C.r[I] = C.tmp[I] = 0;
      for (int d = 0; d < 3; ++d) C.w[3 * I + d] = 0;
    });
  }
  const GridIndex fi = F.index(), ci = C.index();
  // The active coarse nodes: the parents of the active fine ones.
  coarse_nodes.clear();
  for (const int i : fine_nodes)
    if (F.active[i]) {
      int c[3];
      fi.coords(size_t(i), c);
      coarse_nodes.push_back(int(ci(c[0] / 2, c[1] / 2, c[2] / 2)));
    }
  std::sort(coarse_nodes.begin(), coarse_nodes.end());
  coarse_nodes.erase(std::unique(coarse_nodes.begin(), coarse_nodes.end()), coarse_nodes.end());
  for_each_listed(coarse_nodes, [&](size_t I) {
    int c[3];
    ci.coords(I, c);
    uint8_t act = 0, fix = 0;
    Real sum = 0;
    int children = 0;
    for (int a = 2 * c[0]; a < std::min(2 * c[0] + 2, F.n[0]); ++a)
      for (int b = 2 * c[1]; b < std::min(2 * c[1] + 2, F.n[1]); ++b)
        for (int e = 2 * c[2]; e < std::min(2 * c[2] + 2, F.n[2]); ++e) {
          const size_t i = fi(a, b, e);
          ++children;
          if (!F.active[i]) continue;
          act = 1;
          fix |= F.fixed[i];
          sum += F.diag0[i];
        }
    C.active[I] = act;
    C.fixed[I] = fix;
    C.free[I] = act && !fix;
    C.diag0[I] = sum / children;
    for (int d = 0; d < 3; ++d) {
      if (c[d] + 1 >= C.n[d]) continue;
      // fine faces crossing this coarse face: children on the high side of I in direction d
      int lo[3], hi[3];
      for (int e = 0; e < 3; ++e) {
        lo[e] = 2 * c[e];
        hi[e] = std::min(2 * c[e] + 2, F.n[e]);
      }
      lo[d] = 2 * c[d] + 1;
      hi[d] = lo[d] + 1;
      Real ws = 0;
      int faces = 0;
      for (int a = lo[0]; a < hi[0]; ++a)
        for (int b = lo[1]; b < hi[1]; ++b)
          for (int e = lo[2]; e < hi[2]; ++e) {
            ws += F.w[3 * fi(a, b, e) + d];
            ++faces;
          }
      C.w[3 * I + d] = ws / faces / 4;
    }
  });
  // Lumped Galerkin non-conduction diagonal: the free fine nodes' diag0 times their prolongation
  // row sums (1 inside, less next to non-free coarse nodes), gathered with the restriction weights.
  for_each_listed(fine_nodes, [&](size_t i) { F.tmp[i] = F.free[i] ? F.diag0[i] * prolongate_node(F, fi, C, ci, i, nullptr) : 0; });
  for_each_listed(coarse_nodes, [&](size_t I) { C.diag0[I] = C.free[I] ? std::max(C.diag0[I], restrict_node(F, fi, ci, I, F.tmp)) : 0; });
  for_each_listed(coarse_nodes, [&](size_t I) { C.diag[I] = diagonal_node(C, ci, I); });
}

// Boundary band of width 2: free nodes with a non-free or missing neighbour or a convective face,
// and their free neighbours. The coarsest level is relaxed as a whole (its "band" is every free node).
// Red nodes first (gauss_seidel).
void GridMultigrid::find_boundary(size_t l) {
  MgLevel& L = levels_[l];
  const std::vector<int>& nodes = nodes_[l];
  const GridIndex id = L.index();
  const auto on_band = [&](size_t i) {
    if (!L.free[i]) return false;
    int c[3];
    id.coords(i, c);
    for (int d = 0; d < 3; ++d) {
      if (L.n[d] == 1) continue;
      if (c[d] + 1 >= L.n[d] || !L.free[id.up(i, c, d)] || c[d] == 0 || !L.free[id.down(i, c, d)]) return true;
    }
    return false;
  };
  const bool coarsest = l + 1 == levels_.size();
  const long m = long(nodes.size());
  std::vector<uint8_t> take(m, 0);
#pragma omp parallel for schedule(static)
  for (long t = 0; t < m; ++t) {
    const size_t i = size_t(nodes[t]);
    if (!L.free[i]) continue;
    if (coarsest || on_band(i)) {
      take[t] = 1;
      continue;
    }
    int c[3];
    id.coords(i, c);
    for (int d = 0; d < 3; ++d)
      if ((c[d] + 1 < L.n[d] && on_band(id.up(i, c, d))) || (c[d] > 0 && on_band(id.down(i, c, d)))) take[t] = 1;
  }
  L.boundary.clear();
  for (int colour = 0; colour < 2; ++colour) {
    for (long t = 0; t < m; ++t) {
      int c[3];
      id.coords(size_t(nodes[t]), c);
      if (take[t] && (c[0] + c[1] + c[2]) % 2 == colour) L.boundary.push_back(nodes[t]);
    }
    if (colour == 0) red_[l] = L.boundary.size();
  }
}

void GridMultigrid::apply(const MgLevel& L, const NodeReals& x, NodeReals& y) {
  const GridIndex id = L.index();
  const long n = long(L.size());
#pragma omp parallel for schedule(static)
  for (long i = 0; i < n; ++i) y[i] = L.free[i] ? apply_node(L, id, size_t(i), x) : 0;
}

void GridMultigrid::apply_level(size_t l, const NodeReals& x, NodeReals& y) const {
  const MgLevel& L = levels_[l];
  const GridIndex id = L.index();
  for_each_listed(nodes_[l], [&](size_t i) { y[i] = L.free[i] ? apply_node(L, id, i, x) : 0; });
}

void GridMultigrid::apply_fine(const NodeReals& x, NodeReals& y) const { apply_level(0, x, y); }

void GridMultigrid::jacobi(size_t l) {
  MgLevel& L = levels_[l];
  apply_level(l, L.x, L.tmp);
  for_each_listed(nodes_[l], [&](size_t i) {
    if (L.free[i]) L.x[i] += kJacobiOmega * (L.r[i] - L.tmp[i]) / L.diag[i];
  });
}

// Symmetric V-cycle (pre-smoother: boundary Gauss-Seidel then Jacobi; post-smoother its adjoint), so
// that it is a valid CG preconditioner. Approximately solves A_l x_l = r_l from x_l = 0.
void GridMultigrid::vcycle(size_t l) {
  MgLevel& L = levels_[l];
  const std::vector<int>& nodes = nodes_[l];
  for_each_listed(nodes, [&](size_t i) { L.x[i] = 0; });
  if (l + 1 == levels_.size()) {
    for (int s = 0; s < kCoarsestSweeps; ++s) {
      gauss_seidel(L, red_[l], true);
      gauss_seidel(L, red_[l], false);
    }
    return;
  }
  for (int s = 0; s < kBoundarySmooth; ++s) gauss_seidel(L, red_[l], true);
  for (int s = 0; s < kPreSmooth; ++s) jacobi(l);
  apply_level(l, L.x, L.tmp);
  MgLevel& C = levels_[l + 1];
  // Restriction of the residual (restrict_node: the transpose of the prolongation, weights summing to 1).
  for_each_listed(nodes, [&](size_t i) { L.tmp[i] = L.r[i] - L.tmp[i]; });
  const GridIndex li = L.index(), ci = C.index();
  for_each_listed(nodes_[l + 1], [&](size_t I) { C.r[I] = C.free[I] ? restrict_node(L, li, ci, I, L.tmp) : 0; });
  vcycle(l + 1);
  // Trilinear (cell-centred) prolongation of the coarse correction onto the free fine nodes.
  for_each_listed(nodes, [&](size_t i) {
    if (L.free[i]) L.x[i] += prolongate_node(L, li, C, ci, i, &C.x);
  });
  for (int s = 0; s < kPreSmooth; ++s) jacobi(l);
  for (int s = 0; s < kBoundarySmooth; ++s) gauss_seidel(L, red_[l], false);
}

void GridMultigrid::precondition(const NodeReals& r, NodeReals& z) {
  MgLevel& L = levels_[0];
  for_each_listed(nodes_[0], [&](size_t i) { L.r[i] = r[i]; });
  vcycle(0);
  for_each_listed(nodes_[0], [&](size_t i) { z[i] = L.x[i]; });
}

void GridMultigrid::add_coarse_correction(const NodeReals& r, NodeReals& z) {
  if (levels_.size() < 2) return;
  MgLevel& F = levels_[0];
  MgLevel& C = levels_[1];
  const GridIndex fi = F.index(), ci = C.index();
  for_each_listed(nodes_[1], [&](size_t I) { C.r[I] = C.free[I] ? restrict_node(F, fi, ci, I, r) : 0; });
  vcycle(1);
  for_each_listed(nodes_[0], [&](size_t i) {
    if (F.free[i]) z[i] += prolongate_node(F, fi, C, ci, i, &C.x);
  });
}

}  // namespace rheompm
