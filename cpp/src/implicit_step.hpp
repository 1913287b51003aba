// Scratch of the semi-implicit MPM stepper (cpp/src/implicit_step.cpp): per-particle coefficients of
// the linearized stresses, the nodal unknowns with their constraints, and the Krylov vectors.
#pragma once
#include <cstdint>
#include <vector>

#include "krylov.hpp"
#include "rheompm/real.hpp"

namespace rheompm {

enum Scheme : int { kSchemeExplicit = 0, kSchemeSemiImplicit = 1 };
enum LinearPreconditioner : int { kPrecondJacobi = 0, kPrecondBlockJacobi = 1 };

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
  std::vector<int32_t> dof_of;
  std::vector<uint32_t> node_of;
  std::vector<uint8_t> fix;             // 0 free, 1 normal component prescribed, 2 all prescribed
  std::vector<Real> normal, wfix;       // 3 per unknown
  // Ghost unknowns (wall_ghosts): their mirrored components are w_ghost = sign w_image (image -1: zero),
  // eliminated from the system (implicit_step.cpp, mirror_ghosts / fold_ghosts).
  std::vector<int32_t> ghost_dof, ghost_image;
  std::vector<Real> ghost_sign;         // 3 per ghost unknown; 0: the ghost's own (free) component
  std::vector<Real> mass;               // c_m m_i: the mass term of the operator
  std::vector<Real> block;              // 6 per unknown: the inverse of the preconditioner's block
  std::vector<Real> rhs, x, xc, tmp, ax;  // 3 per unknown
  std::vector<Real> correction;           // 3 per unknown: M (S - I) abar0 (implicit_smoothing_defect)
  KrylovWork krylov;
};

}  // namespace rheompm
