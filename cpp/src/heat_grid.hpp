// C-F heat transfer on a Cartesian node grid: one GS4-I semi-implicit step = prediction, one
// elliptic solve for the temperature-rate increment (matrix-free CG, krylov.hpp, preconditioned by a
// multigrid V-cycle), then the q_NL update. This is the grid-side solver the MPM calls after rasterizing T,
// q_NL and the material fields; standalone it is a finite-volume heat solver. Physics: rheompm/heat.hpp;
// usage: docs/heat.md.
//
// Layout: node (i, j, k) has index (i ny + j) nz + k (a standalone grid) or its block-major index (the
// MPM's grid: GridIndex, so that memory follows the occupied 4^3 blocks); spacing h. T lives on nodes; q_NL is
// staggered: component d of node i is the flux through the face between i and i + e_d, so that
// div grad is the compact 7-point Laplacian and the elimination of q_NL in the solve is exact.
// Boundary conditions: `fixed` nodes keep their T (Dirichlet); faces towards inactive nodes or the
// grid walls carry no flux (insulated) unless the node has h_conv > 0, which adds a convective flux
// h_conv (T - T_amb) (h_conv is the sum of the heat-transfer coefficients of its flagged faces).
// `fill` is the share of a node's cell that holds material (1 on a plain grid; the MPM's partly filled
// surface nodes have less): a face conducts, and passes q_NL, through the harmonic mean of its two
// nodes' fills, so the per-unit-volume material laws hold on every face (docs/derivations.md).
#pragma once
#include <cstddef>
#include <cstdint>
#include <vector>

#include "grid_multigrid.hpp"
#include "krylov.hpp"
#include "rheompm/gs4.hpp"
#include "rheompm/heat.hpp"

namespace rheompm {

using std::size_t;

class HeatGrid {
 public:
  // A standalone grid: every node active, rho_c = k = F_T = fill = 1, the rest 0, every node visited.
  // empty: every field 0 (every node inactive) and no node visited until set_nodes (the MPM's grid: its
  // per-node vectors are lazily zeroed and block-major, resident only in the blocks set_nodes lists).
  HeatGrid(int nx, int ny, int nz, Real h, bool empty = false);

  // Per-node state and material (numpy views in Python). q and q_rate hold 3 values per node.
  NodeReals T, T_rate, q, q_rate;
  NodeReals rho_c, k, ft, tau, fill, source, h_conv, T_amb;
  NodeFlags active, fixed;

  Gs4First params;
  Real tol = Real(1e-10);
  int max_iter = 200;
  std::vector<Real> residual_history;  // relative residual after each PCG iteration of the last solve

  // The nodes the next steps work on, in increasing row-major order (the MPM's: its occupied nodes). Every other
  // node must be inactive; its fields are then neither read nor written, and last_rhs(), apply() and
  // solve() give 0 there. Without it (a standalone grid), every node.
  void set_nodes(std::vector<int> nodes);
  // Consistent starting rates T'_0 = f(T_0, q_0), q'_0 = g(T_0, q_0) (q is set to its Fourier value
  // on faces with tau = 0, where it is algebraic).
  void init_rates();
  // One GS4-I step; throws std::invalid_argument on bad input. A solve that hits max_iter still
  // updates the state and reports converged = false. The solves report the residual ||b - A x|| / ||b||
  // of the returned solution (recomputed, not the recursive one).
  KrylovInfo step(Real dt);
  // The last step repeated from the same start state (T, T', q_NL, q_NL' as before it: the caller
  // restores them) with extra_rhs added to the system's right-hand side: the system and its multigrid
  // hierarchy are reused and the solve starts from the last solution.
  KrylovInfo step_again(const NodeReals& extra_rhs);
  // The elliptic system of the last step (or of a fresh build at dt) applied to x / solved for b:
  // for tests against a direct sparse solve.
  NodeReals apply(const NodeReals& x);
  // b's values on the nodes that are not free are ignored.
  KrylovInfo solve(const NodeReals& b, NodeReals& x, bool warm_start = false);
  NodeReals last_rhs() const { return rhs_; }
  void prepare(Real dt);  // validates and builds the system for step size dt (step() calls it)
  Real total_heat() const;  // sum of rho c T h^3 over active nodes
  int num_levels() const { return mg_.num_levels(); }
  int dim(int d) const { return n_[d]; }
  Real spacing() const { return h_; }
  const GridIndex& index() const { return id_; }  // node (i, j, k) -> its slot in the per-node vectors
  size_t size() const { return id_.storage(); }  // slots per per-node vector (block-major: with padding)

 private:
  int n_[3];
  Real h_;
  GridIndex id_;
  HeatStepCoeffs c_{};
  NodeReals Tp_, keff_, qstar_, rhs_, x_;
  KrylovWork<NodeReals> krylov_;
  GridMultigrid mg_;  // level 0 is the fine system
  // The nodes the passes visit (set_nodes, or all); outside them the vectors above and level 0 hold 0.
  std::vector<int> nodes_;
  bool nodes_given_ = false;
  // Node-list offsets of the dot products' fixed chunks of row-major node indices (ListedSpace).
  std::vector<size_t> chunk_start_;

  ListedSpace space() { return {nodes_, chunk_start_, krylov_.partial}; }
  KrylovInfo solve_free(const NodeReals& b, NodeReals& x, bool warm_start);  // b: 0 on the nodes not free

  void validate(Real dt) const;
  void face(size_t i, size_t j, Real& kf, Real& ftf, Real& tauf, Real& fillf) const;
  void build_fine();
  void update_state();  // the GS4-I update of T, T', q_NL, q_NL' from the solved increment x_
};

}  // namespace rheompm
