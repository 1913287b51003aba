// Python access to the viscosity parameters, the non-local stress rate and the virtual rheometer
// (rheompm._core.viscosity). Python-side validation lives in rheompm/materials.py.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/array.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/tuple.h>

#include <array>
#include <string>
#include <tuple>
#include <vector>

#include "rheometer.hpp"
#include "rheompm/viscosity.hpp"

namespace nb = nanobind;
using namespace rheompm;

namespace {

using Vec6 = std::array<double, 6>;
using M33 = std::array<std::array<double, 3>, 3>;
using Array2 = nb::ndarray<nb::numpy, double, nb::ndim<2>>;

Sym3 to_sym(const Vec6& v) {
  Sym3 s;
  for (int k = 0; k < 6; ++k) s.s[k] = v[k];
  return s;
}
Vec6 from_sym(const Sym3& s) { return {s.s[0], s.s[1], s.s[2], s.s[3], s.s[4], s.s[5]}; }
Mat3 to_mat(const M33& a) {
  Mat3 m;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) m(i, j) = a[i][j];
  return m;
}

Vec6 py_nonlocal_stress_rate(const ViscosityParams& p, const Vec6& sigma, const M33& L) {
  const Sym3 s = to_sym(sigma);
  Sym3 rate;
  switch (nonlocal_stress_rate(p, s, to_mat(L), rate)) {
    case kStretchNonPositive:
      throw nb::value_error(("backbone stretch Lambda^2 = 1 + tr(sigma)/(3 G0) = " +
                             std::to_string(xpp_stretch_squared(p, s)) + " <= 0")
                                .c_str());
    case kStressNonFinite:
      throw nb::value_error("the non-local stress rate is not finite (check the stress and the parameters)");
    default:
      return from_sym(rate);
  }
}

Array2 py_startup(const ViscosityParams& p, const Gs4First& g, const M33& L, double t_end, double dt, bool implicit) {
  auto* rows = new std::vector<double>(rheometer_startup(p, g, to_mat(L), t_end, dt, implicit));
  nb::capsule owner(rows, [](void* q) noexcept { delete static_cast<std::vector<double>*>(q); });
  return Array2(rows->data(), {rows->size() / 7, 7}, owner);
}

std::tuple<Vec6, double, double, bool> py_steady(const ViscosityParams& p, const Gs4First& g, const M33& L,
                                                 double lambda_ref, double tol, double t_max) {
  const SteadyState s = rheometer_steady(p, g, to_mat(L), lambda_ref, tol, t_max);
  return {from_sym(s.stress), s.t, s.residual, s.converged};
}

std::tuple<double, double, int, double, bool> py_oscillatory(const ViscosityParams& p, const Gs4First& g,
                                                             double gamma0, double omega, int steps_per_cycle,
                                                             double tol, int max_cycles) {
  const Oscillation o = rheometer_oscillatory(p, g, gamma0, omega, steps_per_cycle, tol, max_cycles);
  return {o.g_storage, o.g_loss, o.cycles, o.change, o.periodic};
}

}  // namespace

void bind_viscosity(nb::module_& root) {
  nb::module_ m = root.def_submodule("viscosity", "Unified viscosity model (XPP) and the virtual rheometer");
  m.attr("NEWTONIAN") = int(kNewtonian);
  m.attr("OLDROYD_B") = int(kOldroydB);
  m.attr("UCM") = int(kUCM);
  m.attr("XPP") = int(kXPP);

  nb::class_<ViscosityParams>(m, "Params", "C++ ViscosityParams; build it with rheompm.materials.Viscosity.to_params()")
      .def(nb::init<>())
      .def_rw("model", &ViscosityParams::model)
      .def_rw("mu", &ViscosityParams::mu)
      .def_rw("fv", &ViscosityParams::fv)
      .def_rw("lambda_b", &ViscosityParams::lambda_b)
      .def_rw("lambda_0s", &ViscosityParams::lambda_0s)
      .def_rw("alpha", &ViscosityParams::alpha)
      .def_rw("q", &ViscosityParams::q)
      .def_rw("g0", &ViscosityParams::g0);

  m.def("nonlocal_stress_rate", &py_nonlocal_stress_rate, nb::arg("params"), nb::arg("sigma"), nb::arg("L"),
        "D(sigma_NL)/Dt at sigma_NL = (xx, yy, zz, xy, xz, yz) and L_ij = du_i/dx_j; ValueError if invalid.");
  m.def(
      "local_viscous_stress",
      [](const ViscosityParams& p, const M33& L) { return from_sym(local_viscous_stress(p, sym_part(to_mat(L)))); },
      nb::arg("params"), nb::arg("L"), "sigma_L = 2 Fv mu D.");
  m.def(
      "xpp_stretch_squared", [](const ViscosityParams& p, const Vec6& s) { return xpp_stretch_squared(p, to_sym(s)); },
      nb::arg("params"), nb::arg("sigma"));

  nb::exception<RheometerError>(m, "RheometerError", PyExc_RuntimeError);
  m.def("startup", &py_startup, nb::arg("params"), nb::arg("gs4"), nb::arg("L"), nb::arg("t_end"), nb::arg("dt"),
        nb::arg("implicit") = true, "Rows (t, sxx, syy, szz, sxy, sxz, syz) of the total viscous stress.");
  m.def("steady", &py_steady, nb::arg("params"), nb::arg("gs4"), nb::arg("L"), nb::arg("lambda_ref"),
        nb::arg("tol"), nb::arg("t_max"), "(total stress, t reached, final residual, converged).");
  m.def("oscillatory", &py_oscillatory, nb::arg("params"), nb::arg("gs4"), nb::arg("gamma0"), nb::arg("omega"),
        nb::arg("steps_per_cycle"), nb::arg("tol"), nb::arg("max_cycles"),
        "Oscillatory shear gamma0 sin(omega t) from rest: (G', G'', cycles, last relative change, periodic).");
}
