// The state of the Material Point Method (paper sec. 6.1): the particles, the grid and the heat grid, and
// the grid operators the schemes' steppers share. The physics of each phase lives in the headers of
// cpp/include/rheompm; this file owns the data layout and the parallel loops.
#pragma once
#include <array>
#include <cstdint>
#include <cstdlib>
#include <limits>
#include <memory>
#include <new>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <vector>

#include "rheompm/eos.hpp"
#include "rheompm/gs4.hpp"
#include "heat_grid.hpp"
#include "implicit_step.hpp"
#include "lazy_zero.hpp"
#include "rheompm/bspline.hpp"
#include "rheompm/collider.hpp"
#include "rheompm/mat3.hpp"
#include "rheompm/thermal.hpp"
#include "rheompm/viscosity.hpp"

namespace rheompm {

// The particles' outputs of the last step (sigma_L, pressure): written by the stress phase, read by no
// phase, so stored in single precision like the frames that carry them (docs/outputs.md).
using OutputReal = float;

// The grid's blocks and loop chunks (every translation unit of the Solver uses them).
constexpr int kBlock = 4;  // cells per block edge; >= 2 keeps same-colour stencils disjoint
constexpr int kPad = 2;    // grid cells outside each wall
// The step's loops hand out work in chunks as threads ask for it (dynamic schedule), not in one share per
// thread: a thread descheduled by another process on its core delays the others by at most a chunk at
// the phase's barrier. Each iteration writes only its own particle or block, and the reductions are min,
// max and integer sums, so the results do not depend on which thread takes which chunk.
constexpr int kParticleChunk = 2048;
constexpr int kBlockChunk = 8;  // blocks of 4^3 nodes

// Structure of arrays; vector quantities are stored per particle (x of particle p at 3p..3p+2).
// Arrays a scene does not use stay empty (docs/outputs.md, "Arrays a scene does not carry"): the solver
// sets the carries_* flags before the particles are sized, and every phase that reads such an array
// runs only when its flag holds.
struct Particles {
  std::vector<Real> x, v, a;                       // 3 per particle
  std::vector<Real> C;                             // 9, APIC affine velocity C = B D^-1 (row-major, ~ grad v)
  std::vector<Real> F;                             // 9 per particle, row-major
  std::vector<Real> sigma_nl, sigma_nl_rate;       // 6 per particle (xx, yy, zz, xy, xz, yz)
  std::vector<OutputReal> sigma_l;                 // 6, local viscous stress at the last step
  std::vector<Real> mass, volume0, J;              // 1 per particle
  std::vector<OutputReal> pressure;                // 1, the pressure of the last step's force
  std::vector<Real> density, density_rate;         // 1, used when density comes from continuity
  std::vector<Real> T, T_rate;                     // 1, temperature and its rate (thermal scenes)
  std::vector<Real> q_nl, q_nl_rate;               // 3, non-local heat flux q_NL and its rate
  std::vector<int32_t> material;                   // index into the material table
  std::vector<int64_t> id;                         // stable particle id (arrays are reordered)
  bool carries_F = true;         // some material can be solid (liquids need only J = det F)
  bool carries_C = true;         // APIC
  bool carries_sigma_nl = true;  // some material has a non-local stress
  bool carries_T = true;         // heat transfer (T, T')
  bool carries_q_nl = true;      // q_NL has a history (Solver::carries_q_)
  size_t size() const { return mass.size(); }
  void resize(size_t n);
  // Reorder every array so that new position q holds old particle order[q].
  // scratch: any buffer (the solver lends one, Solver::reorder_scratch); it holds each array in turn,
  // whatever its element type, as many columns at a time as fit (grown only if not even one does).
  void permute(const std::vector<uint32_t>& order, std::vector<Real>& scratch);
};

struct Material {
  ViscosityParams viscosity;
  EosParams eos;
  ThermalMaterial thermal;
};


// A half-space boundary: nodes with dot(x - point, normal) <= 0 are constrained.
struct Boundary {
  Real point[3];
  Real normal[3];  // unit, pointing into the liquid
  int type;
  Real friction;
  bool has_temperature = false;  // a fixed-temperature wall (hot pan, cold bed)
  Real temperature = 0;
  Real h_conv = 0, T_ambient = 0;  // a convective wall: -k dT/dn = h_conv (T - T_ambient); 0: insulated
};

// A rigid collider (static or scripted): its field in its own frame and its pose at the end of the
// current step, world x = R local + t, with the solid's velocity v + omega x (x - t) there.
struct Collider {
  ColliderGeometry geometry;  // profile / lattice point into the vectors below (see attach_data)
  std::vector<Real> profile, lattice;
  int type = kContactSticky;
  Real friction = 0;
  bool has_temperature = false;  // its nodes hold this temperature (a hot pan, a cold bed)
  Real temperature = 0;
  Real bound_radius = 0;  // the solid lies within this radius of the local origin (inf: inverted)
  Real R[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1}, t[3] = {0, 0, 0}, v[3] = {0, 0, 0}, omega[3] = {0, 0, 0};
  void attach_data() {
    geometry.profile = profile.data();
    geometry.profile_points = int(profile.size() / 2);
    geometry.lattice = lattice.data();
  }
  // phi at a world point, and (when normal != nullptr) the unit outward normal in world axes.
  Real sdf(const Real x[3], Real h, Real* normal = nullptr) const;
  void velocity_at(const Real x[3], Real out[3]) const;
};

// Per-node values that are zero almost everywhere (which walls hold a node, ghost nodes): stored per block
// of 4^3 nodes, a block's 64 values allocated at its first nonzero, every other node reading as zero. The
// walls' layers touch every row of the grid, so a dense array, even lazily zeroed, would be resident
// everywhere; this costs memory only in the walls' blocks (docs/performance.md, "Grid memory").
template <class T>
class SparseNodeArray {
 public:
  void reset(const int nodes[3]) {  // every node zero
    if (size_t(nodes[0]) * nodes[1] * nodes[2] > std::numeric_limits<uint32_t>::max())
      throw std::invalid_argument("the grid has more than 2^32 nodes");
    for (int a = 0; a < 3; ++a) {
      n_[a] = uint32_t(nodes[a]);
      blocks_[a] = (n_[a] + kEdge - 1) / kEdge;
    }
    slot_.assign(size_t(blocks_[0]) * blocks_[1] * blocks_[2], 0);
    values_.clear();
  }
  T operator[](size_t node) const {
    uint32_t offset;
    const uint32_t s = slot_[locate(node, offset)];
    return s ? values_[size_t(s - 1) * kBlockNodes + offset] : T(0);
  }
  void set(size_t node, T value) {
    uint32_t offset;
    uint32_t& s = slot_[locate(node, offset)];
    if (!s) {
      if (value == T(0)) return;
      values_.resize(values_.size() + kBlockNodes, T(0));
      s = uint32_t(values_.size() / kBlockNodes);
    }
    values_[size_t(s - 1) * kBlockNodes + offset] = value;
  }

 private:
  static constexpr uint32_t kEdge = 4, kBlockNodes = kEdge * kEdge * kEdge;
  // The block of node (i, j, k) = node index (i n1 + j) n2 + k, and the node's place in it.
  size_t locate(size_t node, uint32_t& offset) const {
    const uint32_t idx = uint32_t(node), plane = n_[1] * n_[2];
    const uint32_t i = idx / plane, rest = idx - i * plane, j = rest / n_[2], k = rest - j * n_[2];
    offset = ((i % kEdge) * kEdge + j % kEdge) * kEdge + k % kEdge;
    return (size_t(i / kEdge) * blocks_[1] + j / kEdge) * blocks_[2] + k / kEdge;
  }
  uint32_t n_[3] = {0, 0, 0}, blocks_[3] = {0, 0, 0};
  std::vector<uint32_t> slot_;  // per block: 0 (all zero) or 1 + the index of its values in values_
  std::vector<T> values_;
};

struct GridSpec {
  Real origin[3];  // domain corner (the walls)
  Real size[3];
  Real dx;
};

enum DensityMode : int { kDensityFromJ = 0, kDensityContinuity = 1 };
// Particle-grid velocity transfer: the paper's PIC/FLIP blend, or APIC (docs/derivations.md, "APIC").
enum Transfer : int { kTransferPicFlip = 0, kTransferApic = 1 };

struct SolverParams {
  Gs4Second dynamics;   // GS4-II for x, v, a
  Gs4First stress;      // GS4-I for sigma_NL and the density
  Real flip;            // FLIP fraction in [0, 1] (transfer = pic-flip)
  int transfer = kTransferPicFlip;
  bool smooth_pressure = false;
  // Ghost nodes beyond sticky/slip domain walls mirror the velocity inside, and the nodal v^n, a^n of wall
  // and collider nodes satisfy the contacts before the stress phase (docs/derivations.md, "Ghost nodes").
  bool wall_ghosts = false;  // the force's pressure from the grid (P2G of m p, G2P): less particle noise
  Real gravity[3];
  int density_mode;
  // Heat transfer (off unless a scene enables it): GS4-I parameters of the semi-implicit solve and
  // the convective free surface -k dT/dn = h (T - T_ambient) (h = 0: insulated).
  bool thermal = false;
  Gs4First heat;
  Real surface_h = 0, ambient_T = 0;
  int heat_transfer_corrections = 1;  // heat solves repeated with the transfer defect (Solver::transfer_defect_source)
  Real heat_flip = 1;  // FLIP fraction of the T, T' transfer (docs/derivations.md: PIC smooths T every step)
  bool viscous_heating = false;  // (sigma_L + sigma_NL) : D~ of fluid particles as the heat source
  Real heat_tol = Real(1e-10);
  int heat_max_iter = 200;
  // Time-stepping scheme (Scheme): explicit GS4, or the semi-implicit viscous/pressure solve of
  // implicit_step.cpp with its linear solver controls (relative residual, iteration cap).
  int scheme = kSchemeExplicit;
  Real linear_tol = Real(1e-4);
  int linear_max_iter = 500;
  int linear_preconditioner = kPrecondMultigrid;
  int pressure_space = kPressureCell;  // partitioned scheme
  int pressure_preconditioner = kPrecondJacobi;  // partitioned scheme: kPrecondJacobi or kPrecondMultigrid
  int free_surface_pressure = kSurfacePressureTait;  // explicit scheme: surface particles' pressure
};

// What one step measured; failure fields are set when ok == false.
struct StepReport {
  bool ok = true;
  std::string quantity;
  int64_t particle = -1;
  Real max_speed = 0;
  Real min_J = 1;
  Real max_sound_speed = 0;
  // APIC: the largest isolation eta_p of a particle's affine mode (1 for a particle alone on its nodes,
  // whose mode oscillates at sqrt(12 eta_p) c / dx; docs/derivations.md, "APIC"); 0 for pic-flip.
  Real max_affine_isolation = 0;
  int64_t clamped = 0;
  int heat_iterations = 0;  // PCG iterations of the heat solve (thermal scenes)
  int64_t pushed = 0;       // particles moved out of a collider by the collide phase
  int linear_iterations = 0;  // CG iterations of the semi-implicit velocity solves (both; partitioned:
                              // and of the pressure Poisson solve)
  Real linear_residual = 0;   // final residual relative to the first solve's initial one (partitioned:
                              // the larger of it and the Poisson solve's)
  int pressure_iterations = 0;  // partitioned: CG iterations of the pressure Poisson solve
};

class ExplicitGs4Stepper;
class SemiImplicitStepper;
class PartitionedGs4Stepper;

// The state a step advances (paper sec. 6.1): the particles, the background grid (its nodes, the walls,
// ghost nodes and colliders on it, the block sort of the particles) and the heat grid, with the grid
// operators every scheme's stepper shares: the transfers (transfers.cpp), the walls and colliders
// (grid_constraints.cpp) and the heat solve (heat_coupling.cpp). The steppers (steppers.hpp) advance it;
// the Solver (mpm_solver.hpp) makes their steps transactions.
class MpmState {
 public:
  MpmState(const GridSpec& grid, const SolverParams& params, std::vector<Material> materials,
           std::vector<Boundary> boundaries);

  Particles particles;
  const GridSpec& grid() const { return grid_; }
  const int* nodes() const { return n_; }
  const std::vector<Material>& materials() const { return materials_; }
  SolverParams params;

  // Colliders are added once, before the first step; their poses are set before every step.
  size_t add_collider(Collider c);
  void set_collider_pose(size_t index, const Real R[9], const Real t[3], const Real v[3], const Real omega[3]);
  const std::vector<Collider>& colliders() const { return colliders_; }

  // Seconds spent in each phase since construction, in phase order.
  static const std::vector<std::string>& phase_names();
  const std::vector<double>& phase_seconds() const { return phase_seconds_; }
  void reset_timers();

  // The paper's volume measure: sum over nodes of m_i / rho_i, with m_i and rho_i (mass-weighted
  // particle density) transferred from the current particle positions.
  // Also returns the total grid mass (equal to the particle mass: the weights are a partition of unity).
  std::array<Real, 2> grid_mass_and_volume();
  // Nodes that received mass in the last step.
  int64_t occupied_nodes() const;
  // Blocks (4^3 nodes) some particle stencil reached in the last step: the grid loops visit only these.
  size_t active_block_count() const { return active_blocks_.size(); }

 protected:
  friend class ExplicitGs4Stepper;
  friend class SemiImplicitStepper;
  friend class PartitionedGs4Stepper;
  // The first and the last phases of every scheme's step (transfers.cpp): predict x~, sort, P2G,
  // normalize (the nodal v^n, a^n, v~), the colliders' nodes; and G2P, collide, clamp.
  void grid_from_particles(Real dt);
  void particles_from_grid(Real dt, StepReport& report);
  void predict(Real dt);
  // The FLIP fraction of the velocity and acceleration transfer: APIC transfers like PIC (plus C_p).
  Real flip_fraction() const { return params.transfer == kTransferApic ? Real(0) : params.flip; }
  // The explicit schemes advance the continuity density in G2P, after the grid update (the
  // semi-implicit ones in their solve; the partitioned one keeps it at rest: its pressure holds the volume).
  // APIC in the explicit schemes carries a particle from its transfer position x~ with the grid's motion from
  // there, and takes C's rotation part from the moved offsets (docs/derivations.md, "APIC"); the semi-implicit
  // schemes, whose large steps make a particle's own prediction differ from the grid's at walls, move it by
  // the grid's displacement from x^n.
  bool apic_from_prediction() const { return params.transfer == kTransferApic && params.scheme == kSchemeExplicit; }
  bool continuity_after_update() const {
    return params.density_mode == kDensityContinuity && params.scheme == kSchemeExplicit;
  }
  void place_for_transfer(size_t p, const Real xp[3]);
  void sort_by_block();
  void p2g(Real dt);
  void normalize_grid(Real dt);
  void mark_collider_nodes();
  void apply_boundaries(Real dt);
  void prepare_transfer_back(Real dt);
  void g2p(Real dt, StepReport& report);
  void clamp_to_domain(StepReport& report);
  int64_t push_out_of_colliders();  // particles inside a collider to its surface; returns how many
  // Thermal coupling (sec. 6.1.2): P2G of m c, m c T, m c T' and the nodal material into heat_,
  // the nodal boundary conditions and the solve; G2P with the PIC/FLIP blend (eqs. 42-44).
  void p2g_heat(Real dt);
  void heat_grid_from_particles();
  void solve_heat(Real dt, StepReport& report);
  void g2p_heat(size_t p, const Stencil& s, const HeatStepCoeffs& c);
  // The B-spline stencil of particle p at its transfer position x~; with shifted_axis = d, that of
  // the q_NL faces of component d (at x_i + h/2 e_d).
  // Defined here so that it inlines into the transfer loops.
  Stencil transfer_stencil(size_t p, int shifted_axis = -1) const {
    Real X[3];
    for (int a = 0; a < 3; ++a)
      X[a] = (x_pred_[3 * p + a] - grid_origin_[a]) * inv_dx_ - (a == shifted_axis ? Real(0.5) : Real(0));
    return quadratic_stencil(X, inv_dx_);
  }
  void p2g_heat_source();  // the particles' viscous power to the nodes' source (per unit volume)
  void transfer_defect_source();  // into heat_smooth_: the change of the solve's source
  void restore_heat_state();      // the nodal heat state from before the solve (for its repeat)
  // The predicted particle state shared by the stress phases of every scheme: T at t_{n+W1} (eq. 30;
  // 0 without heat), and q_convect_ = L~ q^p, the explicit upper-convected part of
  // tau (Dq/Dt - L q) + q = -k (1 - F_T) grad T (carries_q_ only).
  Real predicted_temperature(size_t p, const HeatStepCoeffs& c) const {
    return heat_ ? heat_predict(c, particles.T[p], particles.T_rate[p]) : Real(0);
  }
  void store_heat_flux_convection(size_t p, const Material& mat, const Mat3& Lpred, const HeatStepCoeffs& c) {
    Real qp[3];
    for (int a = 0; a < 3; ++a) qp[a] = heat_predict(c, particles.q_nl[3 * p + a], particles.q_nl_rate[3 * p + a]);
    for (int r = 0; r < 3; ++r)
      q_convect_[3 * p + r] = mat.thermal.tau > 0 ? Lpred(r, 0) * qp[0] + Lpred(r, 1) * qp[1] + Lpred(r, 2) * qp[2] : 0;
  }
  // The material's viscosity at the predicted temperature and strain rate: mu(T~) scales the whole
  // viscosity, G0 with it, so the relaxation time lambda_b is kept. The explicit scheme caps mu(T~) at
  // the material's mu, which its step rule uses; the implicit ones take the law's value uncapped.
  ViscosityParams predicted_viscosity(const Material& mat, Real T_pred, const Sym3& D) const {
    ViscosityParams visc = mat.viscosity;
    if (heat_ && mat.thermal.law != kViscosityConstant && visc.mu > 0) {
      const Real cap = params.scheme == kSchemeExplicit ? visc.mu : std::numeric_limits<Real>::infinity();
      const Real ratio = thermal_viscosity(mat.thermal, visc.mu, cap, T_pred, shear_rate(D)) / visc.mu;
      visc.mu *= ratio;
      visc.g0 *= ratio;
    }
    return visc;
  }
  // The box (one point of padding) of the lattice points node / step of the nodes; each node's box index.
  void lattice_box(const std::vector<uint32_t>& nodes, LatticeBox& box, std::vector<int64_t>& box_of, int step = 1) const;
  size_t corner_node(const Stencil& s, int i, int j, int k) const {
    return node_index(s.base[0] + i, s.base[1] + j, s.base[2] + k);
  }
  size_t corner_node(const PressureStencil& s, int i, int j, int k) const {
    return node_index(s.base[0] + s.step * i, s.base[1] + s.step * j, s.base[2] + s.step * k);
  }
  // Free-surface nodes: occupied (occupied(node)) with a face neighbour that is neither occupied nor
  // a step into a wall or collider. Shared by the partitioned pressure and the explicit eq. (29) option.
  template <class Occupied>
  bool on_free_surface(size_t node, Occupied&& occupied, int step = 1) const;  // step: the neighbours' distance
  // Does the step from node to its neighbour nb enter a solid: a wall's half-space (towards the wall;
  // a step along a wall plane does not) or a collider?
  bool enters_solid(size_t node, size_t nb) const;

  template <class Body>
  void for_each_block_colored(Body&& body);
  template <class Body>
  void for_each_active_node(Body&& body);  // body(node index, node) over the nodes of active blocks
  template <class Body>
  void for_each_node_of_block(uint32_t block, Body&& body) const;  // body(node index)

  GridSpec grid_;
  Real inv_dx_;
  Real grid_origin_[3];  // node 0, kPad cells outside the domain
  int n_[3];             // nodes per axis
  int blocks_[3];
  std::vector<Material> materials_;
  std::vector<Boundary> boundaries_;

  // Grid node, two cache lines: P2G writes only the first (mass, v^n, a^n). The second holds the
  // internal force (then the displacement whose gradient updates F) and, in turn, the predicted
  // velocity v~ = v + W1L4 dt a (read by the stress phase) and abar = f/m + g, the acceleration the
  // algorithmic equation asks for (from the grid update on; with APIC, prepare_transfer_back replaces it by
  // the node's displacement d from the transfer configuration, which G2P reads).
  struct alignas(64) Node {
    Real m, v[3], a[3];
    Real f[3];
    union {
      Real v_pred[3];
      Real abar[3];
    };
    union {
      Real p_m;           // sum w m p, then the nodal pressure (smooth_pressure only; until the stress phase)
      Real v_density[3];  // from the grid update on: the velocity the continuity step takes (G2P)
    };
  };
  LazyZeroVector<Node> nodes_;  // resident only in the blocks the steps visit
  SparseNodeArray<uint8_t> constrained_;  // per node: index+1 of the first boundary containing it, 0 if none
  // Every boundary containing a node acts on it (walls.hpp): node -> set index (0: none), each set the
  // boundary indices wall_set_walls_[wall_set_start_[s], wall_set_start_[s + 1]).
  SparseNodeArray<uint16_t> wall_set_of_;
  std::vector<uint32_t> wall_set_start_;
  std::vector<uint8_t> wall_set_walls_;
  void constrain_node(size_t node, bool with_friction, Real v[3]) const;
  // The new velocity v of node i (with mass, not a ghost) as its walls and then its collider allow, with
  // friction (apply_boundaries' rule for one node).
  void constrain_contacts(size_t i, Real v[3]) const;
  // Ghost nodes (outside sticky/slip domain walls) mirror their image's velocity (find_ghost_nodes).
  struct Ghost {
    uint32_t mirror;
    Real sign[3];  // v_ghost = sign v_image per component; 0: the ghost keeps its own
  };
  SparseNodeArray<uint32_t> ghost_of_;  // per node: index+1 into ghosts_, 0 if not a ghost
  std::vector<Ghost> ghosts_;
  void find_ghost_nodes();
  void constrain_grid_state(Real dt);
  void constrain_collider_state(Real dt);
  std::vector<Real> pressure_smooth_;  // per particle: the grid-smoothed pressure (smooth_pressure)
  void smooth_pressures(Real dt);
  std::vector<Collider> colliders_;
  LazyZeroVector<uint8_t> collider_of_;  // per node with mass: index+1 of the first collider containing it

  std::vector<Real> x_pred_;           // predicted positions x~ (3 per particle)
  std::vector<uint32_t> block_of_;     // block index of each particle
  std::vector<uint32_t> order_;        // particle indices sorted by block
  std::vector<uint32_t> cursor_;         // scratch of the counting sort
  std::vector<uint32_t> active_blocks_;  // blocks whose nodes some particle stencil reaches
  std::vector<uint32_t> block_start_;  // offsets into order_, one past the end for the last block
  std::vector<double> phase_seconds_;
  bool nonlocal_stress_ = false;       // some material has a non-local stress sigma_NL

  std::unique_ptr<HeatGrid> heat_;     // on the MPM nodes; only in thermal scenes
  // The nodes of this step's active blocks in increasing order: the heat passes visit only these. Outside
  // them every heat field is 0 (inactive nodes), so p2g_heat clears the last step's nodes, then these.
  std::vector<int> heat_nodes_;
  void find_heat_nodes();
  void clear_heat_node(size_t i);
  // The per-node heat vectors are lazily zeroed like the grid (written only at heat_nodes_) and indexed
  // like the heat grid (heat_node()).
  NodeReals heat_T0_;                  // nodal T before the solve (latent heat's increments; the repeat)
  NodeReals heat_rate0_;               // nodal T' before the solve (for the algorithmic rate)
  NodeReals heat_q_rate0_;             // nodal q_NL' before the solve (a repeated solve restarts from it)
  NodeReals heat_rbar_, heat_smooth_;  // scratch of transfer_defect_source
  NodeReals heat_defect_;              // S rbar - rbar of the last defect pass (0 without one)
  // q_NL travels with the particles only where it has a history: some material with tau > 0 and
  // F_T < 1 (otherwise q_NL is algebraic or zero, and the transfers would only cost time).
  bool carries_q_ = false;
  bool walls_convect_ = false;         // some wall has h_conv > 0
  NodeReals face_mc_;                  // 3 per node: the m c weight of each q_NL face
  // Latent heat in some material: every particle then takes its heat as specific enthalpy, from
  // the nodes' Q_i / M_i (docs/derivations.md, "Latent heat"). Per node: M_i = sum w m, then
  // sum w m H_p and, after the solve, the new specific enthalpy (PIC) and its increment (FLIP);
  // node_r_ = sum w m c / c_eff(T_p) sets the nodal heat capacity.
  bool latent_ = false;
  NodeReals node_m_, node_H_, node_dH_, node_r_;
  NodeReals heat_q0_;                  // nodal q_NL before the solve (FLIP increments)
  std::vector<Real> viscous_power_;    // per particle: V~ (sigma_L + sigma_NL) : D~ of the step (W)
  std::vector<Real> q_convect_;        // 3 per particle: L~ q^p, the upper-convected rate of q_NL

  size_t node_index(int i, int j, int k) const { return (size_t(i) * n_[1] + j) * n_[2] + k; }
  // Node (i, j, k)'s slot in the heat grid's vectors (and the other heat vectors here): block-major, so
  // that their memory follows the active blocks (HeatGrid::index()).
  size_t heat_node(int i, int j, int k) const { return heat_->index()(i, j, k); }
  // body(slot, w) over the 27 heat-grid slots of stencil s with their weights w = w_x w_y w_z, in stencil order.
  template <class Body>
  void for_each_heat_corner(const Stencil& s, Body&& body) const {
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j)
        for (int k = 0; k < 3; ++k) body(heat_node(s.base[0] + i, s.base[1] + j, s.base[2] + k), s.w[0][i] * s.w[1][j] * s.w[2][k]);
  }
  // Coordinate a of node idx.
  Real node_position(size_t idx, int a) const {
    const size_t c = a == 0 ? idx / (size_t(n_[1]) * n_[2]) : (a == 1 ? (idx / n_[2]) % n_[1] : idx % n_[2]);
    return grid_origin_[a] + Real(c) * grid_.dx;
  }
};

template <class Body>
inline void MpmState::for_each_node_of_block(uint32_t b, Body&& body) const {
  const int bz = int(b % blocks_[2]), by = int((b / blocks_[2]) % blocks_[1]), bx = int(b / (size_t(blocks_[2]) * blocks_[1]));
  for (int i = bx * kBlock; i < std::min(n_[0], (bx + 1) * kBlock); ++i)
    for (int j = by * kBlock; j < std::min(n_[1], (by + 1) * kBlock); ++j)
      for (int k = bz * kBlock; k < std::min(n_[2], (bz + 1) * kBlock); ++k) body(node_index(i, j, k));
}

template <class Body>
inline void MpmState::for_each_active_node(Body&& body) {
  const int64_t count = int64_t(active_blocks_.size());
#pragma omp parallel for schedule(dynamic, kBlockChunk)
  for (int64_t t = 0; t < count; ++t) {
    for_each_node_of_block(active_blocks_[t], [&](size_t idx) { body(idx, nodes_[idx]); });
  }
}

// The colour passes over the block-sorted particles: blocks of one colour are two apart on every axis,
// so no two threads scatter into one node (every scheme's scatter phases go this way).
template <class Body>
inline void MpmState::for_each_block_colored(Body&& body) {
  for (int color = 0; color < 8; ++color) {
    const int c[3] = {color & 1, (color >> 1) & 1, (color >> 2) & 1};
    int nb[3];
    for (int a = 0; a < 3; ++a) nb[a] = (blocks_[a] - c[a] + 1) / 2;
    const int64_t count = int64_t(nb[0]) * nb[1] * nb[2];
#pragma omp parallel for schedule(dynamic, 8)
    for (int64_t t = 0; t < count; ++t) {
      const int bz = c[2] + 2 * int(t % nb[2]);
      const int by = c[1] + 2 * int((t / nb[2]) % nb[1]);
      const int bx = c[0] + 2 * int(t / (int64_t(nb[2]) * nb[1]));
      const size_t b = (size_t(bx) * blocks_[1] + by) * blocks_[2] + bz;
      for (uint32_t q = block_start_[b]; q < block_start_[b + 1]; ++q) body(order_[q]);
    }
  }
}

template <class Occupied>
inline bool MpmState::on_free_surface(size_t node, Occupied&& occupied, int step) const {
  const int c[3] = {int(node / (size_t(n_[1]) * n_[2])), int((node / n_[2]) % n_[1]), int(node % n_[2])};
  const int64_t stride[3] = {int64_t(n_[1]) * n_[2], n_[2], 1};
  for (int a = 0; a < 3; ++a)
    for (int side = -1; side <= 1; side += 2) {
      if (c[a] + side * step < 0 || c[a] + side * step >= n_[a]) continue;  // the padding: beyond every wall
      const size_t nb = size_t(int64_t(node) + side * step * stride[a]);
      if (!occupied(nb) && !enters_solid(node, nb)) return true;
    }
  return false;
}

}  // namespace rheompm
