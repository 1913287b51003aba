// The solver a scene runs: the state (MpmState), the stepper of the scene's scheme (steppers.hpp), and
// the step as a transaction (committed only when it succeeds, or taken back: mpm_solver.cpp).
#pragma once
#include <memory>

#include "mpm_state.hpp"
#include "steppers.hpp"

namespace rheompm {

class Solver : public MpmState {
 public:
  Solver(const GridSpec& grid, const SolverParams& params, std::vector<Material> materials,
         std::vector<Boundary> boundaries)
      : MpmState(grid, params, std::move(materials), std::move(boundaries)) {}

  // One step, committed only when it succeeds: on failure (report.ok == false) every particle array
  // and the step count are as before the call, so the caller can retry with a smaller dt. Not
  // transactional (set_transactional(false)): a failed step leaves what it wrote, and the caller restores
  // the state itself (simulation.py: a snapshot and a replay of the steps since).
  StepReport step(Real dt);
  // Takes back the last step, which succeeded (the particles and the step count as before it), for a
  // caller whose own check of the result fails it (simulation.py: a step beyond the stability limit of the
  // state it reached). Throws if there is no such step, or if the solver is not transactional.
  void undo_step();
  // Transactional steps keep a backup of the arrays a step writes (about 200 B per particle); false frees
  // it and steps take none (docs/mpm.md, "Steps are transactional").
  bool transactional() const { return transactional_; }
  void set_transactional(bool on);
  // A step whose fastest particle exceeds this speed fails (a run that blew up); inf: no limit.
  Real speed_limit = std::numeric_limits<Real>::infinity();
  // Keeps buffers alive for the Python bindings' numpy views across growth (bind_mpm.cpp).
  std::shared_ptr<void> view_generation;
  // Sets a, sigma_NL' and rho' consistent with the current positions, velocities and stresses.
  StepReport initialize_rates();
  // Steps taken so far; the particle arrays are reordered by block at the start of every kReorderInterval-th step.
  int64_t steps = 0;
  static constexpr int kReorderInterval = 16;

 private:
  // Transactional steps: before a step, backup_ takes the arrays it can write (for_each_step_array); on
  // failure, or when undo_step takes the step back, they are copied back. The others (mass, volume0,
  // material, id; T, T', q_NL, q_NL' outside thermal scenes; sigma_NL and its rate without a non-local
  // material; C without APIC) do not change in a step; the block reorder (reorder_by_block) happens before
  // the backup.
  template <class Body>
  void for_each_step_array(Particles& from, Particles& to, Body&& body) const;
  Particles backup_;
  int64_t backup_steps_ = -1;          // the step count that goes with backup_; -1: nothing to undo
  void reorder_by_block();
  // The reorder's scratch: the backup's array for the widest particle array (C, F, sigma_NL or x), sized
  // to it; free while the arrays are reordered (before the backup is taken, after it is restored). Without
  // a backup, the predicted positions x~ (3 Reals per particle, free between the reorder's sort and the
  // step's prediction): wider arrays are permuted a few columns at a time.
  std::vector<Real>& reorder_scratch();
  bool transactional_ = true;
  // The permutation of this step's reorder (memory index -> old index); kept only for undo (transactional).
  std::vector<uint32_t> reorder_;
  bool reordered_ = false;             // whether this step began with a reorder (undone with the step)
  StepReport advance(Real dt);         // the phases of step(), which makes them a transaction
  // The scheme's stepper, made for params.scheme when a step begins (the Python layer sets params); the
  // explicit one also gives every scheme its initial rates.
  Stepper& stepper();
  std::unique_ptr<Stepper> stepper_;
  int stepper_scheme_ = -1;
  ExplicitGs4Stepper explicit_{*this};
};

}  // namespace rheompm
