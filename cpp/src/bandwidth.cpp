// The memory bandwidth the phases are measured against (rheompm bench, docs/performance.md): the
// STREAM triad a = b + s c over arrays far larger than the caches, with the OpenMP threads in use.
#include <nanobind/nanobind.h>
#include <omp.h>

#include <algorithm>
#include <cstdint>
#include <memory>

namespace nb = nanobind;

namespace {
// Bytes per second of the best of `repeats` triads over n doubles per array, counted as STREAM counts
// them: 24 bytes per element (two reads, one write; the write-allocate read is not counted).
double triad_bytes_per_s(int64_t n, int repeats) {
  std::unique_ptr<double[]> a(new double[n]), b(new double[n]), c(new double[n]);
  // Each thread first touches the pages it then streams (where memory is split among sockets).
#pragma omp parallel for schedule(static)
  for (int64_t i = 0; i < n; ++i) a[i] = 0, b[i] = 1, c[i] = 2;
  double best = 0;
  const double s = 3;
  for (int r = 0; r < repeats; ++r) {
    const double t0 = omp_get_wtime();
#pragma omp parallel for schedule(static)
    for (int64_t i = 0; i < n; ++i) a[i] = b[i] + s * c[i];
    const double seconds = omp_get_wtime() - t0;
    if (seconds > 0) best = std::max(best, 24.0 * double(n) / seconds);
  }
  return best;
}
}  // namespace

void bind_bandwidth(nb::module_& m) {
  m.def(
      "triad_bytes_per_s",
      [](int64_t n, int repeats) {
        if (n < 1 || repeats < 1) throw nb::value_error("n and repeats must be >= 1");
        nb::gil_scoped_release release;
        return triad_bytes_per_s(n, repeats);
      },
      nb::arg("n") = int64_t(1) << 23, nb::arg("repeats") = 5,
      "STREAM triad bandwidth [bytes/s] (24 bytes per element, best of `repeats`) over three arrays of n doubles");
}
