// Placeholder until this concept lands.
#include <nanobind/nanobind.h>
namespace nb = nanobind;
void bind_mpm(nb::module_&) {}
