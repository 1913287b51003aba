// The time-stepping schemes (paper secs. 4-5 and 6.1), one class and one file each, every step written as
// its list of named phases over the state it advances (MpmState): explicit GS4 and symplectic Euler
// (explicit_step.cpp), semi-implicit backward Euler and GS4 (implicit_step.cpp), partitioned GS4
// (partitioned_step.cpp). The grid operators they share are the state's (mpm_state.hpp).
#pragma once
#include "implicit_step.hpp"
#include "mpm_state.hpp"

namespace rheompm {

class Stepper {
 public:
  virtual ~Stepper() = default;
  // One step's phases, from the transfer to the grid to the particles' update; report.ok = false on failure,
  // with the state left as the phase that failed wrote it (the Solver restores it).
  virtual void advance(Real dt, StepReport& report) = 0;
  // After the consistent initial rates (Solver::initialize_rates): what the scheme adds to them.
  virtual void initialize(StepReport&) {}
};

// Explicit GS4 (eqs. 32-37) and, with its coefficients, symplectic Euler: stresses at the predicted state
// and the force scatter, then the grid update abar = f/m + g.
class ExplicitGs4Stepper final : public Stepper {
 public:
  explicit ExplicitGs4Stepper(MpmState& s) : state(s) {}
  void advance(Real dt, StepReport& report) override;
  // The force of the current state (a zero step), whose f/m + g are the consistent initial accelerations.
  void initial_force(StepReport& report);

 private:
  using Node = MpmState::Node;
  MpmState& state;
  bool initializing_ = false;  // initial_force: also the initial rates of the density and sigma_NL
  void stress_and_force(Real dt, StepReport& report);
  void mark_free_surface_nodes();                            // free_surface_pressure = normal-stress
  bool surface_normal(const Stencil& s, Real normal[3]) const;  // on the surface? and its normal
  LazyZeroVector<uint8_t> surface_node_;
  void grid_update(Real dt);
};

// Semi-implicit backward Euler and GS4 (eqs. 16-21, 54-55): one linear solve per step for the algorithmic
// velocity with the viscous, polymer and Tait pressure stresses linearized per particle.
class SemiImplicitStepper : public Stepper {
 public:
  explicit SemiImplicitStepper(MpmState& s) : state(s) {}
  void advance(Real dt, StepReport& report) override;

 protected:
  using Node = MpmState::Node;
  using Ghost = MpmState::Ghost;
  MpmState& state;
  // In place of the explicit stress+force and grid update: linearized stresses per particle, the nodal
  // unknowns, a PCG solve for the algorithmic velocity and a second one with the consistent-mass defect,
  // then abar on the nodes and the stress/density updates on the particles.
  void implicit_stress_and_force(Real dt, StepReport& report);
  // with_pressure = false leaves the Tait pressure out (the partitioned scheme's viscous solve).
  bool implicit_coefficients(Real dt, bool with_pressure, StepReport& report);
  void implicit_unknowns(Real dt);
  bool implicit_velocity_solve(Real dt, StepReport& report);  // both PCG solves for w
  bool implicit_contact_solve(Real dt, StepReport& report);  // the velocity solve, re-solved with held contacts
  bool implicit_hold_contacts(Real dt);  // separate contacts the solve's v^{n+1} enters: held for a re-solve
  // abar of unknown d (node n) after a solve: a + W1L6 (w - v~) / (W2L5 dt) less the consistent-mass defect
  // (which moved w only: it is not a force); inv = W1L6 / (W2L5 dt).
  Real solved_acceleration(const Node& n, int64_t d, int a, Real inv) const {
    return n.a[a] + inv * (implicit_.x[3 * d + a] - n.v_pred[a]) - implicit_.correction[3 * d + a] / n.m;
  }
  void implicit_apply(const std::vector<Real>& u, std::vector<Real>& y);  // y = (c_m M + K) u
  void implicit_finish(Real dt);  // implicit_particles_finish (compressible), then implicit_node_accelerations
  void implicit_particles_finish(Real dt, bool incompressible);  // sigma_NL, rho, outputs from the velocity implicit_.x
  void implicit_node_accelerations(Real dt);  // abar from the solve (overwrites v~: after the particles' part)
  // Coulomb friction of the separate contacts the solve prescribed, from their reactions, into w.
  void implicit_contact_friction(Real dt);
  void implicit_smoothing_defect(const std::vector<Real>& abar, std::vector<Real>& out);  // M (S - I) abar
  void mirror_ghosts(std::vector<Real>& u) const;  // ghost unknowns = sign * their images
  void fold_ghosts(std::vector<Real>& y) const;    // the transpose: ghost rows onto their images
  void implicit_multigrid_setup();  // the velocity solve's V-cycle hierarchies (implicit_step.cpp)
  ImplicitWork implicit_;
  // body(d, grad w, w) for each node of stencil s that is an unknown d of the semi-implicit solves.
  template <class Body>
  void for_each_unknown_of_stencil(const Stencil& s, Body&& body) const {
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j)
        for (int k = 0; k < 3; ++k) {
          const int32_t d = implicit_.dof_of[state.corner_node(s, i, j, k)];
          if (d < 0) continue;
          Real gw[3];
          weight_gradient(s, i, j, k, gw);
          body(d, gw, s.w[0][i] * s.w[1][j] * s.w[2][k]);
        }
  }
};

// Partitioned GS4 (eq. 26): the semi-implicit viscous/polymer solve without the pressure, then a pressure
// Poisson equation that makes the end velocity divergence free, with the free-surface pressure of eq. (29).
class PartitionedGs4Stepper final : public SemiImplicitStepper {
 public:
  explicit PartitionedGs4Stepper(MpmState& s) : SemiImplicitStepper(s) {}
  void advance(Real dt, StepReport& report) override;
  void initialize(StepReport& report) override { partitioned_initial_projection(report); }

 private:
  // In place of the explicit stress+force and grid update: the viscous/polymer GS4 solve without the
  // pressure, then a pressure Poisson solve that makes the end velocity divergence free (one pressure per
  // cell; the free surface natural).
  void partitioned_stress_and_force(Real dt, StepReport& report);
  void pressure_unknowns();
  void pressure_apply_gradient(const std::vector<Real>& q, std::vector<Real>& f);    // f = A q
  void pressure_apply_divergence(const std::vector<Real>& u, std::vector<Real>& r);  // r = A^T u
  void pressure_jacobi_diagonal();
  bool pressure_poisson(StepReport& report, Real abs_floor);  // L q = pressure_.rhs
  void pressure_volume_defect(const std::vector<Real>& f, std::vector<Real>& r);
  bool partitioned_volume_correction(Real dt, StepReport& report);
  void partitioned_shift_displacement();
  void pressure_masses();                                   // pressure_.inv_mass
  void pressure_multigrid_setup();
  void pressure_multigrid_calibrate(MgLevel& L) const;
  bool use_pressure_multigrid() const { return state.params.pressure_preconditioner == kPrecondMultigrid; }
  void pressure_velocity_change(std::vector<Real>& f) const;  // f (a force) -> P E (E^T M E)^-1 E^T P f
  bool pressure_solve(Real dt, StepReport& report);
  Real pressure_at(size_t p, const std::vector<Real>& q) const;  // p_p = sum N q
  bool pressure_project(const std::vector<Real>& u, Real k, StepReport& report);
  void partitioned_initial_projection(StepReport& report);
  void pressure_finish(Real dt);
  template <class Body>
  void for_each_pressure_unknown(const PressureStencil& ls, Body&& body) const;  // body(d, N): partitioned_step.cpp
  PressureStencil pressure_stencil(size_t p) const {
    Real X[3];
    for (int a = 0; a < 3; ++a) X[a] = (state.x_pred_[3 * p + a] - state.grid_origin_[a]) * state.inv_dx_;
    return state.params.pressure_space == kPressureCell ? cell_stencil(X) : coarse_linear_stencil(X);
  }
  int pressure_step() const { return state.params.pressure_space == kPressureCell ? 1 : 2; }
  int pressure_corners() const { return state.params.pressure_space == kPressureCell ? 1 : 2; }
  PressureWork pressure_;
};

}  // namespace rheompm
