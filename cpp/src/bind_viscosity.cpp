// Placeholder until this concept lands.
#include <nanobind/nanobind.h>
namespace nb = nanobind;
void bind_viscosity(nb::module_&) {}
