// Matrix-free preconditioned conjugate gradients for symmetric positive definite systems.
// The operator and the preconditioner are callables y = A x, z = M^-1 r on flat vectors, so the same
// loop serves any grid operator. Inner products are summed in fixed chunks and then serially, so the
// iterates are the same bits for any thread count (the MPM's promise, docs/mpm.md).
#pragma once
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "rheompm/real.hpp"

namespace rheompm {

struct KrylovInfo {
  int iterations = 0;
  Real residual = 0;  // ||b - A x|| / ||b - A x0|| at return (the recursive residual)
  Real initial = 0;   // ||b - A x0||
  bool converged = true;
};

// Scratch vectors of one solve, kept so that a step does not allocate.
struct KrylovWork {
  std::vector<Real> r, z, p, Ap, partial;
};

inline Real deterministic_dot(const std::vector<Real>& a, const std::vector<Real>& b, std::vector<Real>& partial) {
  constexpr int64_t kChunk = 4096;
  const int64_t n = int64_t(a.size()), chunks = (n + kChunk - 1) / kChunk;
  partial.assign(size_t(chunks), 0);
#pragma omp parallel for schedule(static)
  for (int64_t c = 0; c < chunks; ++c) {
    Real s = 0;
    for (int64_t i = c * kChunk; i < std::min(n, (c + 1) * kChunk); ++i) s += a[i] * b[i];
    partial[c] = s;
  }
  Real s = 0;
  for (const Real v : partial) s += v;
  return s;
}

// Solves A x = b from the initial guess in x until ||r|| <= tol ||r0|| (or ||r|| <= abs_floor).
template <class Op, class Prec>
KrylovInfo pcg(Op&& apply_A, Prec&& apply_Minv, const std::vector<Real>& b, std::vector<Real>& x, Real tol,
               int max_iter, Real abs_floor, KrylovWork& w) {
  const int64_t n = int64_t(b.size());
  w.r.resize(n);
  w.z.resize(n);
  w.p.resize(n);
  w.Ap.resize(n);
  apply_A(x, w.Ap);
#pragma omp parallel for schedule(static)
  for (int64_t i = 0; i < n; ++i) w.r[i] = b[i] - w.Ap[i];
  KrylovInfo info;
  const Real r0 = std::sqrt(deterministic_dot(w.r, w.r, w.partial));
  info.initial = r0;
  if (!(r0 > abs_floor)) {
    info.residual = 0;
    return info;
  }
  apply_Minv(w.r, w.z);
  w.p = w.z;
  Real rz = deterministic_dot(w.r, w.z, w.partial);
  info.converged = false;
  for (int it = 1; it <= max_iter; ++it) {
    apply_A(w.p, w.Ap);
    const Real pAp = deterministic_dot(w.p, w.Ap, w.partial);
    if (!(pAp > 0)) break;  // not positive definite (or breakdown): reported as not converged
    const Real alpha = rz / pAp;
#pragma omp parallel for schedule(static)
    for (int64_t i = 0; i < n; ++i) {
      x[i] += alpha * w.p[i];
      w.r[i] -= alpha * w.Ap[i];
    }
    info.iterations = it;
    const Real rn = std::sqrt(deterministic_dot(w.r, w.r, w.partial));
    info.residual = rn / r0;
    if (rn <= tol * r0 || rn <= abs_floor) {
      info.converged = true;
      break;
    }
    apply_Minv(w.r, w.z);
    const Real rz_new = deterministic_dot(w.r, w.z, w.partial);
    const Real beta = rz_new / rz;
    rz = rz_new;
#pragma omp parallel for schedule(static)
    for (int64_t i = 0; i < n; ++i) w.p[i] = w.z[i] + beta * w.p[i];
  }
  return info;
}

}  // namespace rheompm
