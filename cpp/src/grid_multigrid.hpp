// Geometric multigrid for 7-point operators on a box of nodes: the preconditioners that the heat solve
// (heat_grid.cpp: precondition(), one symmetric V-cycle, a valid CG preconditioner) and the implicit
// velocity and pressure solves (implicit_step.cpp, partitioned_step.cpp: add_coarse_correction(), the
// coarse-grid term of a two-level preconditioner) hand to the shared CG (krylov.hpp). Level 0 is filled
// by the caller; build() adds the coarser levels by rediscretization.
//
// A level's operator: (A x)_i = diag_i x_i - sum over faces of w_f x_neighbour on its free nodes.
// Fixed nodes are active but hold x = 0 (Dirichlet); inactive nodes carry no face (Neumann).
#pragma once
#include <cstddef>
#include <algorithm>
#include <cstdint>
#include <vector>

#include "krylov.hpp"
#include "lazy_zero.hpp"
#include "rheompm/real.hpp"

namespace rheompm {

// Node (i, j, k) of an n[0] x n[1] x n[2] box. Row-major: index (i n[1] + j) n[2] + k. Block-major
// (blocked): the box is cut into 4^3-node blocks (the MPM grid's, kBlock), blocks in row-major order of
// their coordinates, 64 slots each ((i % 4) 16 + (j % 4) 4 + k % 4), so that a 4 KiB page of a per-node
// vector holds whole blocks and memory follows the occupied blocks, not their z-rows (docs/performance.md,
// "Heat-grid memory"); slots past the box's edge are padding, never listed. up()/down(): the neighbour
// in +-e_d of node i at coordinates c (the caller checks that it exists).
struct GridIndex {
  static constexpr int kBlockBits = 2, kBlockNodes = 1 << (3 * kBlockBits);
  int n[3];
  bool blocked;
  int nb[3];     // blocks per axis (blocked)
  size_t s[3];   // strides within a row-major box or within a block
  size_t jump[3];  // blocked: the stride from the last node layer of a block to the first of the next
  explicit GridIndex(const int* dims, bool block_major = false)
      : n{dims[0], dims[1], dims[2]}, blocked(block_major) {
    for (int d = 0; d < 3; ++d) nb[d] = (n[d] + (1 << kBlockBits) - 1) >> kBlockBits;
    if (!blocked) {
      s[0] = size_t(n[1]) * n[2], s[1] = size_t(n[2]), s[2] = 1;
      for (int d = 0; d < 3; ++d) jump[d] = s[d];
      return;
    }
    const size_t bs[3] = {size_t(nb[1]) * nb[2] * kBlockNodes, size_t(nb[2]) * kBlockNodes, size_t(kBlockNodes)};
    s[0] = 16, s[1] = 4, s[2] = 1;
    for (int d = 0; d < 3; ++d) jump[d] = bs[d] - 3 * s[d];
  }
  // Slots of a per-node vector (blocked: the padded blocks).
  size_t storage() const {
    return blocked ? size_t(nb[0]) * nb[1] * nb[2] * kBlockNodes : size_t(n[0]) * n[1] * n[2];
  }
  size_t operator()(int i, int j, int k) const {
    if (!blocked) return (size_t(i) * n[1] + j) * n[2] + k;
    const size_t block = (size_t(i >> kBlockBits) * nb[1] + (j >> kBlockBits)) * nb[2] + (k >> kBlockBits);
    return block * kBlockNodes + size_t(((i & 3) << 4) | ((j & 3) << 2) | (k & 3));
  }
  size_t up(size_t i, const int* c, int d) const { return i + ((c[d] & 3) == 3 ? jump[d] : s[d]); }
  size_t down(size_t i, const int* c, int d) const { return i - ((c[d] & 3) == 0 ? jump[d] : s[d]); }
  // The row-major index of node id (the order of sums that must not depend on the layout).
  size_t row_major(size_t id) const {
    if (!blocked) return id;
    int c[3];
    coords(id, c);
    return (size_t(c[0]) * n[1] + c[1]) * n[2] + c[2];
  }
  // Two divisions, 32-bit where the index fits (several times faster than 64-bit ones on common CPUs;
  // the smoother and matvec passes compute coordinates per node).
  void coords(size_t id, int* c) const {
    if (blocked) {
      const unsigned slot = unsigned(id & (kBlockNodes - 1));
      int b[3];
      split(id >> (3 * kBlockBits), nb, b);
      c[0] = (b[0] << kBlockBits) | int(slot >> 4);
      c[1] = (b[1] << kBlockBits) | int((slot >> 2) & 3);
      c[2] = (b[2] << kBlockBits) | int(slot & 3);
      return;
    }
    split(id, n, c);
  }

 private:
  static void split(size_t id, const int* m, int* c) {
    if (id <= size_t(UINT32_MAX)) {
      const uint32_t u = uint32_t(id), row = u / uint32_t(m[2]), plane = row / uint32_t(m[1]);
      c[2] = int(u - row * uint32_t(m[2]));
      c[1] = int(row - plane * uint32_t(m[1]));
      c[0] = int(plane);
      return;
    }
    const size_t row = id / size_t(m[2]), plane = row / size_t(m[1]);
    c[2] = int(id - row * m[2]);
    c[1] = int(row - plane * m[1]);
    c[0] = int(plane);
  }
};

// Per-node vectors of a level (and of the callers' fields on it): lazily zeroed, so that a level over a
// large, mostly empty box is resident only where its passes write (the heat grid's fine level is the
// MPM's whole grid).
using NodeReals = LazyZeroVector<Real>;
using NodeFlags = LazyZeroVector<uint8_t>;

struct MgLevel {
  int n[3] = {0, 0, 0};
  bool blocked = false;  // block-major node indices (GridIndex); coarser levels take the fine level's
  NodeFlags active, fixed, free;
  NodeReals diag0;  // the part of the diagonal that is not a face weight (a mass or capacity term)
  NodeReals w;      // 3 per node: weight of the face to i + e_d (0 unless both active)
  NodeReals diag;
  std::vector<int> boundary;  // free nodes near a boundary: extra Gauss-Seidel sweeps (McAdams et al.), red ones first
  NodeReals x, r, tmp;
  GridIndex index() const { return GridIndex(n, blocked); }
  size_t size() const { return index().storage(); }
  // nodes[a] nodes per axis, all inactive, without faces or diagonal terms: to be filled before a build.
  // A level of another size gets fresh zeros (resident where written); one of the same size is cleared.
  void reset(const int nodes[3]) {
    for (int a = 0; a < 3; ++a) n[a] = nodes[a];
    const size_t m = size();
    if (active.size() == m && w.size() == 3 * m) {
      for (NodeFlags* v : {&active, &fixed, &free}) std::fill(v->begin(), v->end(), uint8_t(0));
      std::fill(diag0.begin(), diag0.end(), Real(0));
      std::fill(w.begin(), w.end(), Real(0));
      return;
    }
    for (NodeFlags* v : {&active, &fixed, &free}) lazy_zero_reset(*v, m);
    lazy_zero_reset(diag0, m);
    lazy_zero_reset(w, 3 * m);
  }
};

// A box of lattice points, lo + [0, n) per axis, indexed as GridIndex.
struct LatticeBox {
  int lo[3] = {0, 0, 0}, n[3] = {0, 0, 0};
  size_t size() const { return size_t(n[0]) * n[1] * n[2]; }
  size_t index(const int* c) const { return (size_t(c[0] - lo[0]) * n[1] + (c[1] - lo[1])) * n[2] + (c[2] - lo[2]); }
};

class GridMultigrid {
 public:
  // Level 0, to be filled (n, active, fixed, free, diag0, w, diag) before build().
  MgLevel& fine() {
    if (levels_.empty()) levels_.emplace_back();
    return levels_[0];
  }
  const MgLevel& fine() const { return levels_[0]; }
  bool empty() const { return levels_.empty(); }
  int num_levels() const { return int(levels_.size()); }
  // diag = diag0 + the weights of the faces to active neighbours, on every node of L.
  static void assemble_diagonal(MgLevel& L);
  // The coarser levels and each level's scratch, from a filled level 0.
  void build();
  // y = A x on level L (zero on the nodes that are not free).
  static void apply(const MgLevel& L, const NodeReals& x, NodeReals& y);
  // The nodes of level 0 that may be active, in increasing order (a caller that knows them: the MPM's
  // heat solve, its occupied nodes). Every other node of level 0 must be inactive, and the passes then
  // neither read nor write it (apply_fine, precondition and add_coarse_correction leave y, z there as they
  // are): the work follows these nodes. Without it, every node of level 0 is visited. Coarse levels always
  // visit only their active nodes.
  void set_fine_nodes(std::vector<int> nodes);
  // y = A x on level 0 over its nodes (set_fine_nodes; zero on those that are not free).
  void apply_fine(const NodeReals& x, NodeReals& y) const;
  // z = one V-cycle from zero for A z = r (r, z: one value per fine node).
  void precondition(const NodeReals& r, NodeReals& z);
  // z += P V_1 R r: the coarse-grid correction of a two-level additive preconditioner, a V-cycle from
  // level 1 down on the restricted r, prolongated (R = P^T / 8 and level 1 ~ R A P, so the term is
  // P (P^T A P)^-1 P^T r approximately, symmetric positive semidefinite). Nothing with one level.
  void add_coarse_correction(const NodeReals& r, NodeReals& z);

 private:
  std::vector<MgLevel> levels_;
  // Per level, the nodes the passes visit (increasing order): level 0's from set_fine_nodes or all,
  // the coarser levels' active nodes. Outside them every level vector holds 0.
  std::vector<std::vector<int>> nodes_;
  bool fine_nodes_given_ = false;
  std::vector<size_t> red_;  // per level: how many of boundary's nodes are red (the first ones)
  void apply_level(size_t l, const NodeReals& x, NodeReals& y) const;
  void jacobi(size_t l);
  void coarsen(size_t l);  // level l + 1 from level l
  void find_boundary(size_t l);
  void vcycle(size_t l);
};

}  // namespace rheompm
