// Python access to the C-F heat grid solver (rheompm._core.heat). The fields are writable numpy
// views shaped like the grid; rheompm/heat.py wraps the class with validation and errors.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/tuple.h>
#include <nanobind/stl/vector.h>

#include <tuple>
#include <vector>

#include "heat_grid.hpp"

namespace nb = nanobind;
using namespace rheompm;

namespace {

template <class T>
nb::ndarray<nb::numpy, T> grid_view(HeatGrid& g, LazyZeroVector<T>& data, size_t comps) {
  const size_t shape[4] = {size_t(g.dim(0)), size_t(g.dim(1)), size_t(g.dim(2)), comps};
  return nb::ndarray<nb::numpy, T>(data.data(), comps == 1 ? 3 : 4, shape, nb::handle());
}

using Flat = nb::ndarray<nb::numpy, const Real, nb::ndim<1>, nb::c_contig>;

NodeReals to_vector(const Flat& a) { return NodeReals(a.data(), a.data() + a.size()); }

nb::ndarray<nb::numpy, Real> to_array(NodeReals&& v) {
  auto* heap = new NodeReals(std::move(v));
  nb::capsule owner(heap, [](void* p) noexcept { delete static_cast<NodeReals*>(p); });
  const size_t shape[1] = {heap->size()};
  return nb::ndarray<nb::numpy, Real>(heap->data(), 1, shape, owner);
}

}  // namespace

void bind_heat(nb::module_& root) {
  nb::module_ m = root.def_submodule("heat", "C-F heat transfer on a node grid (GS4-I semi-implicit, MG-PCG)");

  nb::class_<HeatGrid>(m, "HeatGrid")
      .def(nb::init<int, int, int, Real>(), nb::arg("nx"), nb::arg("ny"), nb::arg("nz"), nb::arg("h"))
      .def_rw("params", &HeatGrid::params, "GS4-I parameters (implicit: W1L6, W2L5 > 0)")
      .def_rw("tol", &HeatGrid::tol, "relative residual at which PCG stops")
      .def_rw("max_iter", &HeatGrid::max_iter, "PCG iteration cap")
      .def_prop_ro("shape", [](const HeatGrid& g) { return std::make_tuple(g.dim(0), g.dim(1), g.dim(2)); })
      .def_prop_ro("h", &HeatGrid::spacing)
      .def_prop_ro("num_levels", &HeatGrid::num_levels, "multigrid levels of the last build")
      .def_prop_ro("residual_history", [](const HeatGrid& g) { return g.residual_history; })
      .def("init_rates", &HeatGrid::init_rates)
      .def("prepare", &HeatGrid::prepare, nb::arg("dt"), "validate and build the step's elliptic system")
      .def(
          "step",
          [](HeatGrid& g, Real dt) {
            const KrylovInfo i = g.step(dt);
            return std::make_tuple(i.iterations, i.residual, i.converged);
          },
          nb::arg("dt"), "one GS4-I step; returns (iterations, relative residual, converged)")
      .def("apply", [](HeatGrid& g, const Flat& x) { return to_array(g.apply(to_vector(x))); }, nb::arg("x"))
      .def(
          "solve",
          [](HeatGrid& g, const Flat& b) {
            NodeReals x;
            const KrylovInfo i = g.solve(to_vector(b), x);
            return std::make_tuple(to_array(std::move(x)), i.iterations, i.residual, i.converged);
          },
          nb::arg("b"))
      .def("last_rhs", [](const HeatGrid& g) { return to_array(g.last_rhs()); })
      .def("total_heat", &HeatGrid::total_heat)
#define RHEOMPM_HEAT_VIEW(name, comps) \
  .def_prop_ro(#name, [](HeatGrid& g) { return grid_view(g, g.name, comps); }, nb::rv_policy::reference_internal)
          RHEOMPM_HEAT_VIEW(T, 1) RHEOMPM_HEAT_VIEW(T_rate, 1) RHEOMPM_HEAT_VIEW(q, 3) RHEOMPM_HEAT_VIEW(q_rate, 3)
              RHEOMPM_HEAT_VIEW(rho_c, 1) RHEOMPM_HEAT_VIEW(k, 1) RHEOMPM_HEAT_VIEW(ft, 1) RHEOMPM_HEAT_VIEW(tau, 1)
                  RHEOMPM_HEAT_VIEW(fill, 1)
                  RHEOMPM_HEAT_VIEW(source, 1) RHEOMPM_HEAT_VIEW(h_conv, 1) RHEOMPM_HEAT_VIEW(T_amb, 1)
                      RHEOMPM_HEAT_VIEW(active, 1) RHEOMPM_HEAT_VIEW(fixed, 1);
#undef RHEOMPM_HEAT_VIEW
}
