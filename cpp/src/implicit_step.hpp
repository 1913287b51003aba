// Scratch of the semi-implicit MPM steppers (cpp/src/implicit_step.cpp): per-particle coefficients of
// the linearized stresses, the nodal unknowns with their constraints, and the Krylov vectors; and of
// the partitioned scheme's pressure Poisson solve (cpp/src/partitioned_step.cpp).
#pragma once
#include <omp.h>

#include <algorithm>
#include <cstdint>
#include <vector>

#include "grid_multigrid.hpp"
#include "krylov.hpp"
#include "rheompm/real.hpp"

namespace rheompm {

enum Scheme : int { kSchemeExplicit = 0, kSchemeSemiImplicit = 1, kSchemePartitioned = 2 };
// The pressure of free-surface particles in the explicit scheme: the EOS, or eq. (29) (sec. 5.4).
enum FreeSurfacePressure : int { kSurfacePressureTait = 0, kSurfacePressureNormalStress = 1 };
// multigrid: block Jacobi plus a coarse-grid correction by multigrid V-cycles (docs/derivations.md,
// "Multigrid preconditioner"), for the velocity solve; the pressure solve is Jacobi-preconditioned always.
enum LinearPreconditioner : int { kPrecondJacobi = 0, kPrecondBlockJacobi = 1, kPrecondMultigrid = 2 };
// The partitioned scheme's pressure space: one value per cell, or trilinear on every second node.
enum PressureSpace : int { kPressureCell = 0, kPressureCoarseLinear = 1 };

// Per grid node, the index of its unknown or -1: stored as index + 1 in lazily zeroed memory, so a node no
// step reached reads -1 without being resident (a dense -1 fill would cost 4 B on every node of the grid:
// docs/performance.md, "Grid memory"). Reads and writes as a vector of int32_t.
class NodeDofIndex {
 public:
  class Ref {
   public:
    explicit Ref(int32_t& plus1) : plus1_(plus1) {}
    Ref& operator=(int32_t index) {
      plus1_ = index + 1;
      return *this;
    }
    operator int32_t() const { return plus1_ - 1; }

   private:
    int32_t& plus1_;
  };
  size_t size() const { return plus1_.size(); }
  // n nodes, each holding value (-1, no unknown, costs nothing until written).
  void assign(size_t n, int32_t value) {
    lazy_zero_reset(plus1_, n);
    if (value != -1) std::fill(plus1_.begin(), plus1_.end(), value + 1);
  }
  int32_t operator[](size_t node) const { return plus1_[node] - 1; }
  Ref operator[](size_t node) { return Ref(plus1_[node]); }

 private:
  LazyZeroVector<int32_t> plus1_;
};

struct ImplicitWork {
  // Per particle: the stress at the algorithmic state is affine in the algorithmic velocity w,
  //   sigma~ = s0 + 2 mu D(w) + bulk tr(D(w)) I,
  // with V = m / rho~ frozen at the prediction.
  std::vector<Real> vol, mu, bulk, s0;  // s0: 6 per particle
  std::vector<Real> p0;                 // the pressure's explicit part: p~ = p0 - bulk div w
  std::vector<Real> ds0, ds_gain;       // sigma_NL' increment = ds0 + ds_gain D(w) (6 and 1 per particle)
  std::vector<Real> mu_local;           // Fv mu(T): the local viscous stress 2 mu_local D(w) (an output)
  std::vector<uint8_t> solid;           // solid phase: its deviatoric stress is explicit, in s0
  // Per grid node: index of its unknown (-1: no mass); per unknown: its node, constraint and data.
  NodeDofIndex dof_of;
  std::vector<uint32_t> node_of;
  std::vector<uint8_t> fix;             // as project(): 0 free, 1 normal prescribed, 2 all, 3 tangent free
  std::vector<Real> normal, wfix;       // 3 per unknown
  // Per unknown: its separate contacts held closed in this step's re-solve (implicit_hold_contacts).
  std::vector<uint8_t> held;
  // Per unknown: a separate contact with friction prescribes part of w (its Coulomb friction needs the
  // contact's normal reaction: implicit_contact_friction).
  std::vector<uint8_t> frictional;
  // Ghost unknowns (wall_ghosts): their mirrored components are w_ghost = sign w_image (image -1: zero),
  // eliminated from the system (implicit_step.cpp, mirror_ghosts / fold_ghosts).
  std::vector<int32_t> ghost_dof, ghost_image;
  std::vector<Real> ghost_sign;         // 3 per ghost unknown; 0: the ghost's own (free) component
  std::vector<Real> mass;               // c_m m_i: the mass term of the operator
  std::vector<Real> block;              // 6 per unknown: the inverse of the preconditioner's block
  std::vector<Real> rhs, x, xc, tmp, ax;  // 3 per unknown
  std::vector<Real> correction;           // 3 per unknown: M (S - I) abar0 (implicit_smoothing_defect)
  std::vector<Real> b;                    // 3 per unknown: the right-hand side without the constraints (folded)
  KrylovWork<> krylov;
  // The multigrid preconditioner: per unknown sum_p N V mu and sum_p N V (mu + bulk) (its face weights),
  // one hierarchy per velocity component on the box of the unknowns, and each unknown's box point.
  bool multigrid_active = false;  // this step's solve takes the coarse correction
  std::vector<Real> viscosity;    // 2 per unknown
  GridMultigrid mg[3];
  LatticeBox box;
  std::vector<int64_t> box_of;
  NodeReals box_r, box_z;
  std::vector<Real> mg_z;
};

// The partitioned scheme's pressure: one unknown per grid cell holding particles (P0); a particle's
// pressure is its cell's.
struct PressureWork {
  NodeDofIndex dof_of;                  // per grid node: index of the unknown of the cell it is the base of
  std::vector<uint32_t> node_of;        // per unknown: its cell's base node
  // No free surface (a liquid filling a closed container): the Poisson matrix is singular, its null
  // space the constant pressure; the solve then works on mean-free vectors (pressure_poisson).
  bool closed = false;
  std::vector<Real> diag_inv;           // Jacobi: 1 / L_jj
  std::vector<Real> rhs, q, tmp;        // per unknown
  std::vector<Real> ubar, force;        // 3 per velocity unknown: end velocity without pressure; A q (after pressure_finish: its abar increment)
  std::vector<Real> inv_mass;           // 3 per velocity unknown: (E^T M E)^-1, ghosts folded on their images
  std::vector<Real> shift;              // 3 per velocity unknown: the volume correction of the displacement
  // The multigrid preconditioner: a 7-point Laplacian on the unknowns' lattice (pressure_multigrid_setup).
  GridMultigrid mg;
  LatticeBox box;
  std::vector<int64_t> box_of;
  NodeReals box_r, box_z;                     // box vectors
  std::vector<Real> vol, mass;                // per unknown sum_p N V_p, sum_p N m_p
  std::vector<Real> mg_z, mg_t;               // per unknown: the cycle's scratch
  std::vector<uint32_t> cell_start, cell_order, cell_of, cell_next;  // particles by trilinear cell (Jacobi)
  KrylovWork<> krylov;
};

// Adds the seconds of its scope to a phase timer (the steppers' phases are timed as the explicit ones).
struct ScopedSeconds {
  double& acc;
  double t0;
  explicit ScopedSeconds(double& a) : acc(a), t0(omp_get_wtime()) {}
  ~ScopedSeconds() { acc += omp_get_wtime() - t0; }
};

// Projection of a nodal vector onto the free components of a velocity unknown (fix 0: all free,
// 1: the component along n prescribed, 2: all prescribed, 3: only the component along n free, where
// two slip walls meet and n is their common tangent).
inline void project(uint8_t fix, const Real* n, Real* u) {
  if (fix == 2) {
    u[0] = u[1] = u[2] = 0;
  } else if (fix == 1 || fix == 3) {
    const Real un = u[0] * n[0] + u[1] * n[1] + u[2] * n[2];
    for (int a = 0; a < 3; ++a) u[a] = fix == 1 ? u[a] - un * n[a] : un * n[a];
  }
}

}  // namespace rheompm
