// Python access to the MPM solver: construction from plain values, particle arrays as numpy
// views (no copies), one step at a time, and per-phase timings.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>
#include <nanobind/stl/array.h>

#include <array>
#include <cmath>
#include <memory>
#include <stdexcept>

#include <omp.h>

#include "mpm_solver.hpp"

namespace nb = nanobind;
using namespace rheompm;

namespace {

// Particle arrays are handed out as numpy views. A view must not outlive its buffer: the arrays
// reallocate when they grow (emitters) and die with the solver. So every view owns a capsule with a
// reference to the solver and a share of the solver's current "generation"; growing the arrays while a
// view of the current generation is alive moves the whole Particles (all its buffers) into that
// generation, which the views keep alive, and continues with a copy. An old view then still reads the
// values from before the growth, safely; sim.particles gives fresh views on every access.
struct ViewGeneration {
  std::vector<std::unique_ptr<Particles>> retired;
};
struct ViewOwner {
  std::shared_ptr<ViewGeneration> generation;
  nb::object solver;
};
std::shared_ptr<ViewGeneration> generation_of(Solver& s) {
  if (!s.view_generation) s.view_generation = std::make_shared<ViewGeneration>();
  return std::static_pointer_cast<ViewGeneration>(s.view_generation);
}

template <class T>
nb::ndarray<nb::numpy, T> view(Solver& s, std::vector<T>& data, size_t n, size_t cols) {
  auto* owner = new ViewOwner{generation_of(s), nb::borrow(nb::find(&s))};
  nb::capsule keep(owner, [](void* p) noexcept { delete static_cast<ViewOwner*>(p); });
  if (cols == 1) return nb::ndarray<nb::numpy, T>(data.data(), {n}, keep);
  return nb::ndarray<nb::numpy, T>(data.data(), {n, cols}, keep);
}

// An array the scene does not carry (Particles::carries_*) reads as zeros: a read-only view of one zero
// with zero strides, which costs no memory.
template <class T>
nb::object view_or_zeros(Solver& s, std::vector<T>& data, size_t cols) {
  const size_t n = s.particles.size();
  if (data.size() == n * cols) return nb::cast(view(s, data, n, cols));
  static const T zero = 0;
  const size_t shape[2] = {n, cols};
  const int64_t strides[2] = {0, 0};
  return nb::cast(nb::ndarray<nb::numpy, const T>(&zero, cols == 1 ? 1 : 2, shape, nb::handle(), strides),
                  nb::rv_policy::reference);
}

std::vector<std::string> absent_arrays(const Solver& s) {
  std::vector<std::string> names;
  if (!s.particles.carries_C) names.push_back("C");
  if (!s.particles.carries_F) names.push_back("F");
  if (!s.particles.carries_sigma_nl) names.insert(names.end(), {"sigma_nl", "sigma_nl_rate"});
  if (!s.particles.carries_T) names.insert(names.end(), {"T", "T_rate"});
  if (!s.particles.carries_q_nl) names.insert(names.end(), {"q_nl", "q_nl_rate"});
  return names;
}

void resize_particles(Solver& s, size_t n) {
  // The solver holds one reference to its generation; each live view another.
  if (n > s.particles.size() && s.view_generation && s.view_generation.use_count() > 1) {
    auto old = std::make_unique<Particles>(std::move(s.particles));
    s.particles = *old;  // new buffers with the same values; the old ones stay with the views
    generation_of(s)->retired.push_back(std::move(old));
    s.view_generation = std::make_shared<ViewGeneration>();
  }
  s.particles.resize(n);
}

Real get(const nb::dict& d, const char* key) {
  if (!d.contains(key)) throw std::invalid_argument(std::string("material is missing '") + key + "'");
  return nb::cast<Real>(d[key]);
}

ThermalMaterial thermal_from_dict(const nb::dict& t) {
  ThermalMaterial th;
  th.k = get(t, "k");
  th.c = get(t, "c");
  th.ft = get(t, "ft");
  th.tau = get(t, "tau");
  th.has_solid = nb::cast<bool>(t["has_solid"]);
  th.melting_point = get(t, "melting_point");
  th.shear_modulus = get(t, "shear_modulus");
  th.latent_heat = get(t, "latent_heat");
  th.melting_range = get(t, "melting_range");
  if (th.latent_heat < 0 || (th.latent_heat > 0 && !(th.melting_range > 0 && th.has_solid)))
    throw std::invalid_argument("latent_heat must be >= 0; > 0 needs melting_range > 0 and a melting_point");
  th.law = static_cast<int>(get(t, "law"));
  const auto table_T = nb::cast<std::vector<Real>>(t["table_T"]);
  const auto table_mu = nb::cast<std::vector<Real>>(t["table_mu"]);
  if (table_T.size() != table_mu.size() || table_T.size() > size_t(kMaxTablePoints))
    throw std::invalid_argument("viscosity table: T and mu need the same length, at most 16 points");
  th.table_size = int(table_T.size());
  for (size_t i = 0; i < table_T.size(); ++i) {
    th.table_T[i] = table_T[i];
    th.table_log_mu[i] = std::log(table_mu[i]);
  }
  th.D1 = get(t, "D1");
  th.A1 = get(t, "A1");
  th.A2 = get(t, "A2");
  th.T_star = get(t, "T_star");
  th.tau_star = get(t, "tau_star");
  th.one_minus_n = get(t, "one_minus_n");
  return th;
}

Material material_from_dict(const nb::dict& d) {
  Material m;
  m.viscosity.model = static_cast<int>(get(d, "model"));
  m.viscosity.mu = get(d, "mu");
  m.viscosity.fv = get(d, "fv");
  m.viscosity.lambda_b = get(d, "lambda_b");
  m.viscosity.lambda_0s = get(d, "lambda_0s");
  m.viscosity.alpha = get(d, "alpha");
  m.viscosity.q = get(d, "q");
  m.viscosity.g0 = get(d, "g0");
  m.eos.rho0 = get(d, "rho0");
  m.eos.c0 = get(d, "c0");
  m.eos.gamma = get(d, "gamma");
  if (d.contains("thermal")) m.thermal = thermal_from_dict(nb::cast<nb::dict>(d["thermal"]));
  return m;
}

Boundary boundary_from_dict(const nb::dict& d) {
  Boundary b;
  const auto point = nb::cast<std::array<Real, 3>>(d["point"]);
  const auto normal = nb::cast<std::array<Real, 3>>(d["normal"]);
  for (int a = 0; a < 3; ++a) {
    b.point[a] = point[a];
    b.normal[a] = normal[a];
  }
  b.type = nb::cast<int>(d["type"]);
  b.friction = nb::cast<Real>(d["friction"]);
  if (d.contains("temperature")) {
    b.has_temperature = true;
    b.temperature = nb::cast<Real>(d["temperature"]);
  }
  if (d.contains("h")) {
    b.h_conv = nb::cast<Real>(d["h"]);
    b.T_ambient = nb::cast<Real>(d["T_ambient"]);
  }
  return b;
}

using Field = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using Points = nb::ndarray<const double, nb::shape<-1, 3>, nb::c_contig, nb::device::cpu>;

// {shape, type, friction, bound_radius, thickness, invert} plus the shape's fields: half (box), radius
// (sphere, cylinder), half_height (cylinder), profile [r0, y0, r1, ...] and closed (revolve),
// lattice (flat, k fastest), dims, lattice_origin, spacing (lattice); optional temperature.
Collider collider_from_dict(const nb::dict& d) {
  Collider c;
  ColliderGeometry& g = c.geometry;
  g.shape = nb::cast<int>(d["shape"]);
  c.type = nb::cast<int>(d["type"]);
  c.friction = nb::cast<Real>(d["friction"]);
  c.bound_radius = nb::cast<Real>(d["bound_radius"]);
  g.thickness = nb::cast<Real>(d["thickness"]);
  g.invert = nb::cast<bool>(d["invert"]);
  if (d.contains("temperature")) {
    c.has_temperature = true;
    c.temperature = nb::cast<Real>(d["temperature"]);
  }
  if (d.contains("half")) {
    const auto h = nb::cast<std::array<Real, 3>>(d["half"]);
    std::copy(h.begin(), h.end(), g.half);
  }
  if (d.contains("radius")) g.radius = nb::cast<Real>(d["radius"]);
  if (d.contains("half_height")) g.half_height = nb::cast<Real>(d["half_height"]);
  if (d.contains("profile")) {
    c.profile = nb::cast<std::vector<Real>>(d["profile"]);
    g.profile_closed = nb::cast<bool>(d["closed"]);
    if (c.profile.size() < 4 || c.profile.size() % 2) throw std::invalid_argument("profile needs >= 2 (r, y) points");
  }
  if (d.contains("lattice")) {
    const Field f = nb::cast<Field>(d["lattice"]);
    c.lattice.assign(f.data(), f.data() + f.size());
    const auto dims = nb::cast<std::array<int, 3>>(d["dims"]);
    const auto o = nb::cast<std::array<Real, 3>>(d["lattice_origin"]);
    for (int a = 0; a < 3; ++a) {
      if (dims[a] < 2) throw std::invalid_argument("a collider lattice needs >= 2 points per axis");
      g.dims[a] = dims[a];
      g.lattice_origin[a] = o[a];
    }
    g.spacing = nb::cast<Real>(d["spacing"]);
    if (c.lattice.size() != size_t(dims[0]) * dims[1] * dims[2])
      throw std::invalid_argument("collider lattice size does not match its dims");
  }
  return c;
}

nb::dict report_dict(const StepReport& r) {
  nb::dict d;
  d["ok"] = r.ok;
  d["quantity"] = r.quantity;
  d["particle"] = r.particle;
  d["max_speed"] = r.max_speed;
  d["min_J"] = r.min_J;
  d["max_sound_speed"] = r.max_sound_speed;
  d["max_affine_isolation"] = r.max_affine_isolation;
  d["clamped"] = r.clamped;
  d["heat_iterations"] = r.heat_iterations;
  d["pushed"] = r.pushed;
  d["linear_iterations"] = r.linear_iterations;
  d["linear_residual"] = r.linear_residual;
  d["pressure_iterations"] = r.pressure_iterations;
  return d;
}

}  // namespace

void bind_mpm(nb::module_& root) {
  nb::module_ m = root.def_submodule("mpm", "Explicit GS4 MPM solver");
  m.def("set_num_threads", [](int n) { omp_set_num_threads(n); }, nb::arg("n"));
  m.def("max_threads", [] { return omp_get_max_threads(); });
  m.def(
      "normal_stress_pressure",
      [](std::array<Real, 6> sigma_v, std::array<Real, 3> n) { return normal_stress_pressure(Sym3{{sigma_v[0], sigma_v[1], sigma_v[2], sigma_v[3], sigma_v[4], sigma_v[5]}}, n.data()); },
      nb::arg("sigma_v"), nb::arg("n"),
      "eq. (29) as derived from eq. (28): n . sigma_v . n / |n|^2 (sigma_v as xx, yy, zz, xy, xz, yz)");
  m.def("law_viscosity",
        [](const nb::dict& thermal, Real mu, Real T, Real rate) { return law_viscosity(thermal_from_dict(thermal), mu, T, rate); },
        nb::arg("thermal"), nb::arg("mu"), nb::arg("T"), nb::arg("shear_rate"),
        "mu(T, shear rate) of a material's viscosity law within the law's own bound (no scheme's cap)");
  m.attr("STICKY") = int(kContactSticky);
  m.attr("SLIP") = int(kContactSlip);
  m.attr("SEPARATE") = int(kContactSeparate);
  m.attr("DENSITY_FROM_J") = int(kDensityFromJ);
  m.attr("DENSITY_CONTINUITY") = int(kDensityContinuity);
  m.attr("PRECOND_JACOBI") = int(kPrecondJacobi);
  m.attr("PRECOND_BLOCK_JACOBI") = int(kPrecondBlockJacobi);
  m.attr("PRECOND_MULTIGRID") = int(kPrecondMultigrid);
  m.attr("TRANSFER_PIC_FLIP") = int(kTransferPicFlip);
  m.attr("TRANSFER_APIC") = int(kTransferApic);
  m.attr("SURFACE_PRESSURE_TAIT") = int(kSurfacePressureTait);
  m.attr("PRESSURE_CELL") = int(kPressureCell);
  m.attr("PRESSURE_COARSE_LINEAR") = int(kPressureCoarseLinear);
  m.attr("SURFACE_PRESSURE_NORMAL_STRESS") = int(kSurfacePressureNormalStress);

  nb::class_<Solver>(m, "Solver")
      .def_ro_static("REORDER_INTERVAL", &Solver::kReorderInterval, "steps between reorders of the particle arrays")
      .def(
          "__init__",
          [](Solver* self, std::array<Real, 3> origin, std::array<Real, 3> size, Real dx, const Gs4Second& dynamics,
             const Gs4First& stress, Real flip, std::array<Real, 3> gravity, int density_mode, nb::list materials,
             nb::list boundaries, nb::object thermal, nb::object implicit, int transfer, bool smooth_pressure,
             bool wall_ghosts, int free_surface_pressure) {
            GridSpec grid;
            SolverParams params;
            for (int a = 0; a < 3; ++a) {
              grid.origin[a] = origin[a];
              grid.size[a] = size[a];
              params.gravity[a] = gravity[a];
            }
            grid.dx = dx;
            params.dynamics = dynamics;
            params.stress = stress;
            params.flip = flip;
            params.density_mode = density_mode;
            if (transfer != kTransferPicFlip && transfer != kTransferApic)
              throw std::invalid_argument("transfer must be TRANSFER_PIC_FLIP or TRANSFER_APIC");
            params.transfer = transfer;
            if (smooth_pressure && density_mode != kDensityContinuity)
              throw std::invalid_argument("smooth_pressure needs the continuity density");
            params.smooth_pressure = smooth_pressure;
            params.wall_ghosts = wall_ghosts;
            if (free_surface_pressure != kSurfacePressureTait && free_surface_pressure != kSurfacePressureNormalStress)
              throw std::invalid_argument("free_surface_pressure must be SURFACE_PRESSURE_TAIT or _NORMAL_STRESS");
            params.free_surface_pressure = free_surface_pressure;
            if (!thermal.is_none()) {  // {heat: Gs4First, surface_h, ambient_T, flip, tol, max_iter, viscous_heating[, transfer_corrections]}
              const nb::dict t = nb::cast<nb::dict>(thermal);
              params.thermal = true;
              params.heat = nb::cast<Gs4First>(t["heat"]);
              params.surface_h = nb::cast<Real>(t["surface_h"]);
              params.ambient_T = nb::cast<Real>(t["ambient_T"]);
              params.heat_tol = nb::cast<Real>(t["tol"]);
              params.heat_flip = nb::cast<Real>(t["flip"]);
              params.heat_max_iter = nb::cast<int>(t["max_iter"]);
              params.viscous_heating = nb::cast<bool>(t["viscous_heating"]);
              if (t.contains("transfer_corrections"))
                params.heat_transfer_corrections = nb::cast<int>(t["transfer_corrections"]);
            }
            if (!implicit.is_none()) {  // {tol, max_iter, preconditioner[, partitioned]}: the implicit schemes
              const nb::dict s = nb::cast<nb::dict>(implicit);
              params.scheme = s.contains("partitioned") && nb::cast<bool>(s["partitioned"]) ? kSchemePartitioned
                                                                                             : kSchemeSemiImplicit;
              params.linear_tol = nb::cast<Real>(s["tol"]);
              params.linear_max_iter = nb::cast<int>(s["max_iter"]);
              params.linear_preconditioner = nb::cast<int>(s["preconditioner"]);
              if (s.contains("pressure_space")) params.pressure_space = nb::cast<int>(s["pressure_space"]);
              if (params.pressure_space != kPressureCell && params.pressure_space != kPressureCoarseLinear)
                throw std::invalid_argument("pressure_space must be PRESSURE_CELL or PRESSURE_COARSE_LINEAR");
              if (s.contains("pressure_preconditioner")) params.pressure_preconditioner = nb::cast<int>(s["pressure_preconditioner"]);
              if (params.pressure_preconditioner != kPrecondJacobi && params.pressure_preconditioner != kPrecondMultigrid)
                throw std::invalid_argument("pressure_preconditioner must be PRECOND_JACOBI or PRECOND_MULTIGRID");
            }
            std::vector<Material> mats;
            for (nb::handle h : materials) mats.push_back(material_from_dict(nb::cast<nb::dict>(h)));
            std::vector<Boundary> walls;
            for (nb::handle h : boundaries) walls.push_back(boundary_from_dict(nb::cast<nb::dict>(h)));
            new (self) Solver(grid, params, std::move(mats), std::move(walls));
          },
          nb::arg("origin"), nb::arg("size"), nb::arg("dx"), nb::arg("dynamics"), nb::arg("stress"),
          nb::arg("flip"), nb::arg("gravity"), nb::arg("density_mode"), nb::arg("materials"),
          nb::arg("boundaries"), nb::arg("thermal") = nb::none(), nb::arg("implicit") = nb::none(),
          nb::arg("transfer") = int(kTransferPicFlip), nb::arg("smooth_pressure") = false, nb::arg("wall_ghosts") = false,
          nb::arg("free_surface_pressure") = int(kSurfacePressureTait))
      .def("add_collider", [](Solver& s, const nb::dict& d) { return s.add_collider(collider_from_dict(d)); },
           nb::arg("collider"), "Add a rigid collider (see collider_from_dict); returns its index.")
      .def("set_collider_pose",
           [](Solver& s, size_t i, std::array<Real, 9> R, std::array<Real, 3> t, std::array<Real, 3> v,
              std::array<Real, 3> omega) { s.set_collider_pose(i, R.data(), t.data(), v.data(), omega.data()); },
           nb::arg("index"), nb::arg("R"), nb::arg("t"), nb::arg("v"), nb::arg("omega"),
           "Pose at the end of the next step (world = R local + t, R row-major) and the solid's velocity.")
      .def("collider_sdf",
           [](const Solver& s, size_t i, const Points& points) {
             if (i >= s.colliders().size()) throw std::out_of_range("no collider " + std::to_string(i));
             std::vector<Real> out(points.shape(0));
             for (size_t p = 0; p < out.size(); ++p) {
               const Real x[3] = {Real(points(p, 0)), Real(points(p, 1)), Real(points(p, 2))};
               out[p] = s.colliders()[i].sdf(x, 0);
             }
             return out;
           },
           nb::arg("index"), nb::arg("points"), "Signed distance of collider index at world points (N, 3).")
      .def("resize", &resize_particles, nb::arg("n"),
           "Resize the particle arrays; views obtained before keep the old values (read the arrays again).")
      .def_prop_ro("num_particles", [](const Solver& s) { return s.particles.size(); })
      .def_prop_ro("nodes", [](const Solver& s) { return std::array<int, 3>{s.nodes()[0], s.nodes()[1], s.nodes()[2]}; })
      .def_rw("speed_limit", &Solver::speed_limit, "a step whose fastest particle exceeds this speed fails")
      .def("step",
           [](Solver& s, Real dt) {
             StepReport r;
             {
               nb::gil_scoped_release release;
               r = s.step(dt);
             }
             return report_dict(r);
           },
           nb::arg("dt"))
      .def("undo_step", &Solver::undo_step, "take back the last (successful) step: particles and step count")
      .def_prop_rw("transactional", &Solver::transactional, &Solver::set_transactional,
                   "steps back up the arrays they write and restore them on failure (undo_step); False frees the "
                   "backup: a failed step leaves its writes, and the caller restores the state")
      .def("initialize_rates",
           [](Solver& s) {
             StepReport r;
             {
               nb::gil_scoped_release release;
               r = s.initialize_rates();
             }
             return report_dict(r);
           })
      .def("grid_mass_and_volume", &Solver::grid_mass_and_volume,
           "(sum m_i, sum m_i / rho_i) on the grid from the current particle positions")
      .def("occupied_nodes", &Solver::occupied_nodes)
      .def("active_blocks", [](const Solver& s) { return s.active_block_count(); },
           "blocks of 4^3 nodes the last step's grid loops visited")
      .def("phase_seconds",
           [](const Solver& s) {
             nb::dict d;
             const auto& names = Solver::phase_names();
             for (size_t i = 0; i < names.size(); ++i) d[names[i].c_str()] = s.phase_seconds()[i];
             return d;
           })
      .def("reset_timers", &Solver::reset_timers)
      .def_prop_ro("absent_arrays", &absent_arrays,
                   "particle arrays this scene does not carry: they read as zeros (docs/outputs.md)")
#define RHEOMPM_VIEW(name, cols)                                                                     \
  .def_prop_ro(                                                                                      \
      #name, [](Solver& s) { return view_or_zeros(s, s.particles.name, cols); },                    \
      nb::rv_policy::reference)
      RHEOMPM_VIEW(x, 3) RHEOMPM_VIEW(v, 3) RHEOMPM_VIEW(a, 3) RHEOMPM_VIEW(C, 9) RHEOMPM_VIEW(F, 9) RHEOMPM_VIEW(sigma_nl, 6)
          RHEOMPM_VIEW(sigma_nl_rate, 6) RHEOMPM_VIEW(sigma_l, 6) RHEOMPM_VIEW(mass, 1) RHEOMPM_VIEW(volume0, 1)
              RHEOMPM_VIEW(J, 1) RHEOMPM_VIEW(pressure, 1) RHEOMPM_VIEW(density, 1)
                  RHEOMPM_VIEW(density_rate, 1) RHEOMPM_VIEW(T, 1) RHEOMPM_VIEW(T_rate, 1) RHEOMPM_VIEW(q_nl, 3) RHEOMPM_VIEW(q_nl_rate, 3) RHEOMPM_VIEW(material, 1) RHEOMPM_VIEW(id, 1)
      .def_rw("steps", &Solver::steps, "steps taken (decides when particles are reordered)");
#undef RHEOMPM_VIEW
}
