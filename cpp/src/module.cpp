// The one extension module, rheompm._core: each concept binds itself from its own file.
#include <nanobind/nanobind.h>

namespace nb = nanobind;

void bind_gs4(nb::module_& m);
void bind_viscosity(nb::module_& m);
void bind_mpm(nb::module_& m);
void bind_heat(nb::module_& m);
void bind_geometry(nb::module_& m);
void bind_bandwidth(nb::module_& m);

NB_MODULE(_core, m) {
  m.doc() = "rheompm C++ core";
  m.attr("scalar") = "float64";  // the core's Real (rheompm/real.hpp); checkpoints record it
  bind_gs4(m);
  bind_viscosity(m);
  bind_mpm(m);
  bind_heat(m);
  bind_geometry(m);
  bind_bandwidth(m);
}
