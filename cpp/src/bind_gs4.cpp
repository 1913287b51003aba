// Python access to the GS4 parameters and to reference integrators of scalar test problems.
// The integrators call the same update formulas as the MPM and the rheometer (gs4.hpp).
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>

#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

#include "rheompm/gs4.hpp"

namespace nb = nanobind;
using namespace rheompm;

namespace {

using Array2 = nb::ndarray<nb::numpy, double, nb::ndim<2>>;

Array2 to_array(std::vector<double>&& data, size_t rows, size_t cols) {
  auto* heap = new std::vector<double>(std::move(data));
  nb::capsule owner(heap, [](void* p) noexcept { delete static_cast<std::vector<double>*>(p); });
  return Array2(heap->data(), {rows, cols}, owner);
}

// Scalar first-order test problems u' = f(u).
struct FirstOrderProblem {
  std::string kind;
  double lam;
  double f(double u) const { return kind == "linear" ? -lam * u : lam * u * (1 - u); }
  double dfdu(double u) const { return kind == "linear" ? -lam : lam * (1 - 2 * u); }
};

// Scalar second-order test problems a = F(x, v).
struct SecondOrderProblem {
  std::string kind;
  double omega, zeta;
  double F(double x, double v) const {
    const double spring = kind == "oscillator" ? x : std::sin(x);
    return -omega * omega * spring - 2 * zeta * omega * v;
  }
  double dFdx(double x) const { return -omega * omega * (kind == "oscillator" ? 1.0 : std::cos(x)); }
  double dFdv() const { return -2 * zeta * omega; }
};

void check_kind(const std::string& kind, const char* a, const char* b) {
  if (kind != a && kind != b)
    throw std::invalid_argument("problem must be '" + std::string(a) + "' or '" + b + "', got '" + kind + "'");
}

// Returns rows (t, u, u') for n + 1 instants; the rate starts consistent, u'_0 = f(u_0).
Array2 integrate_first(const Gs4First& p, const std::string& kind, double lam, double u0, double dt, int n,
                       bool implicit) {
  check_kind(kind, "linear", "logistic");
  const FirstOrderProblem prob{kind, lam};
  double u = u0, ud = prob.f(u0);
  std::vector<double> out;
  out.reserve(3 * (n + 1));
  out.insert(out.end(), {0.0, u, ud});
  for (int s = 0; s < n; ++s) {
    double d = gs4_rate_increment(p, prob.f(gs4_predict(p, u, ud, dt)), ud);
    if (implicit) {  // Newton on g(d) = u'_n + W1L6 d - f(u~(d))
      for (int it = 0; it < 50; ++it) {
        const double ut = gs4_predict(p, u, ud, dt) + p.W2L5 * dt * d;
        const double g = ud + p.W1L6 * d - prob.f(ut);
        const double dg = p.W1L6 - prob.dfdu(ut) * p.W2L5 * dt;
        const double step = g / dg;
        d -= step;
        if (std::abs(step) <= 1e-15 * (1 + std::abs(d))) break;
      }
    }
    gs4_update(p, u, ud, d, dt);
    out.insert(out.end(), {(s + 1) * dt, u, ud});
  }
  return to_array(std::move(out), n + 1, 3);
}

// Returns rows (t, x, v, a); the acceleration starts from equilibrium, a_0 = F(x_0, v_0).
Array2 integrate_second(const Gs4Second& p, const std::string& kind, double omega, double zeta, double x0,
                        double v0, double dt, int n, bool implicit) {
  check_kind(kind, "oscillator", "pendulum");
  const SecondOrderProblem prob{kind, omega, zeta};
  double x = x0, v = v0, a = prob.F(x0, v0);
  std::vector<double> out;
  out.reserve(4 * (n + 1));
  out.insert(out.end(), {0.0, x, v, a});
  for (int s = 0; s < n; ++s) {
    const double xp = gs4_predict_position(p, x, v, a, dt), vp = gs4_predict_velocity(p, v, a, dt);
    double d = gs4_acceleration_increment(p, prob.F(xp, vp), a);
    if (implicit) {  // Newton on g(d) = a_n + W1L6 d - F(x~(d), v~(d))
      for (int it = 0; it < 50; ++it) {
        const double xt = xp + p.W3L3 * dt * dt * d, vt = vp + p.W2L5 * dt * d;
        const double g = a + p.W1L6 * d - prob.F(xt, vt);
        const double dg = p.W1L6 - prob.dFdx(xt) * p.W3L3 * dt * dt - prob.dFdv() * p.W2L5 * dt;
        const double step = g / dg;
        d -= step;
        if (std::abs(step) <= 1e-15 * (1 + std::abs(d))) break;
      }
    }
    gs4_update(p, x, v, a, d, dt);
    out.insert(out.end(), {(s + 1) * dt, x, v, a});
  }
  return to_array(std::move(out), n + 1, 4);
}

}  // namespace

void bind_gs4(nb::module_& root) {
  nb::module_ m = root.def_submodule("gs4", "GS4 algorithmic parameters and reference integrators");

  nb::class_<Gs4First>(m, "FirstOrderParams", "GS4-I parameters for first-order systems (value, rate)")
      .def_ro("W1", &Gs4First::W1)
      .def_ro("W1L4", &Gs4First::W1L4)
      .def_ro("W1L6", &Gs4First::W1L6)
      .def_ro("W2L5", &Gs4First::W2L5)
      .def_ro("l4", &Gs4First::l4)
      .def_ro("l5", &Gs4First::l5)
      .def("__repr__", [](const Gs4First& p) {
        return "FirstOrderParams(W1=" + std::to_string(p.W1) + ", W1L4=" + std::to_string(p.W1L4) +
               ", W1L6=" + std::to_string(p.W1L6) + ", W2L5=" + std::to_string(p.W2L5) +
               ", l4=" + std::to_string(p.l4) + ", l5=" + std::to_string(p.l5) + ")";
      });

  nb::class_<Gs4Second>(m, "SecondOrderParams", "GS4-II parameters for second-order systems (x, v, a)")
      .def_ro("W1", &Gs4Second::W1)
      .def_ro("W1L1", &Gs4Second::W1L1)
      .def_ro("W2L2", &Gs4Second::W2L2)
      .def_ro("W3L3", &Gs4Second::W3L3)
      .def_ro("W1L4", &Gs4Second::W1L4)
      .def_ro("W2L5", &Gs4Second::W2L5)
      .def_ro("W1L6", &Gs4Second::W1L6)
      .def_ro("l1", &Gs4Second::l1)
      .def_ro("l2", &Gs4Second::l2)
      .def_ro("l3", &Gs4Second::l3)
      .def_ro("l4", &Gs4Second::l4)
      .def_ro("l5", &Gs4Second::l5);

  m.def("_first_order", &gs4_first, nb::arg("rho_inf"), nb::arg("rho_inf_s"));
  m.def("_backward_euler_first", &backward_euler_first);
  m.def("_forward_euler_first", &forward_euler_first);
  m.def("_second_order", &gs4_second, nb::arg("rho_inf"), nb::arg("rho_inf_s"));
  m.def("_second_order_paper", &gs4_second_paper, nb::arg("rho_inf"), nb::arg("rho_inf_s"));
  m.def("_backward_euler_second", &backward_euler_second);
  m.def("_with_l3", [](Gs4Second p, Real l3) { p.l3 = l3; return p; }, nb::arg("params"), nb::arg("l3"),
        "A copy of params with lambda3 replaced (tests: the printed eq. 46 typo lambda3 = 1/lambda5).");
  m.def("_symplectic_euler_second", &symplectic_euler_second);

  m.def("integrate_first_order", &integrate_first, nb::arg("params"), nb::arg("problem"), nb::arg("lam"),
        nb::arg("u0"), nb::arg("dt"), nb::arg("steps"), nb::arg("implicit"),
        "Integrate u' = -lam u ('linear') or u' = lam u (1 - u) ('logistic'); rows (t, u, u').");
  m.def("integrate_second_order", &integrate_second, nb::arg("params"), nb::arg("problem"), nb::arg("omega"),
        nb::arg("zeta"), nb::arg("x0"), nb::arg("v0"), nb::arg("dt"), nb::arg("steps"), nb::arg("implicit"),
        "Integrate x'' = -omega^2 x - 2 zeta omega x' ('oscillator') or with sin(x) ('pendulum'); "
        "rows (t, x, v, a).");
}
