// Constants and small helpers the solver's translation units share (mpm_solver.cpp, transfers.cpp,
// explicit_step.cpp, heat_coupling.cpp, grid_constraints.cpp, implicit_step.cpp): not part of the Solver's interface.
#pragma once
#include <omp.h>

#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

#include "rheompm/real.hpp"

namespace rheompm {
namespace solver_detail {
// A node's 3-vector and a stencil's sums of them in one 4-lane register (the 4th lane unused): the
// gathers keep their 18-27 sums in registers instead of spilling scalars to the stack, and one
// instruction does x, y and z (docs/performance.md, "Issue 14, 2026-12-18").
#if defined(__GNUC__)
typedef Real Lanes __attribute__((vector_size(4 * sizeof(Real))));
#else
struct Lanes {
  Real l[4];
  Real operator[](int i) const { return l[i]; }
  friend Lanes operator*(Lanes a, Real b) { return {{a.l[0] * b, a.l[1] * b, a.l[2] * b, a.l[3] * b}}; }
  friend Lanes operator*(Real b, Lanes a) { return a * b; }
  friend Lanes operator+(Lanes a, Lanes b) { return {{a.l[0] + b.l[0], a.l[1] + b.l[1], a.l[2] + b.l[2], a.l[3] + b.l[3]}}; }
  Lanes& operator+=(Lanes b) { return *this = *this + b; }
};
#endif
// Lanes of p[0..3]: p[3] must be readable (a following field of the same node); its lane is ignored.
inline Lanes load_lanes(const Real* p) {
  Lanes v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
// p[0..3] = the lanes of v: p[3] must be a following field of the same node that may take v[3].
inline void store_lanes(Real* p, Lanes v) { std::memcpy(p, &v, sizeof v); }

struct PhaseTimer {
  std::vector<double>& acc;
  int phase;
  double t0;
  PhaseTimer(std::vector<double>& a, int p) : acc(a), phase(p), t0(omp_get_wtime()) {}
  ~PhaseTimer() { acc[phase] += omp_get_wtime() - t0; }
};
enum Phase { kBackup, kPredict, kSort, kP2G, kNormalize, kStress, kHeat, kGridUpdate, kBoundaries, kG2P, kCollide, kNumPhases };

inline std::string cells_text(Real cells) {
  char text[32];
  std::snprintf(text, sizeof text, "%.3g", double(cells));
  return text;
}
}  // namespace solver_detail
using namespace solver_detail;
}  // namespace rheompm
