// The linear-solver layer: matrix-free preconditioned conjugate gradients for symmetric positive definite
// systems, shared by the implicit schemes (velocity and pressure solves on flat unknown vectors) and the heat
// solve (on its grid's listed nodes). The operator and the preconditioner are callables y = A x, z = M^-1 r;
// an index space says which entries the vector passes visit and how inner products are summed:
// DenseSpace, entries 0 .. n-1 of a flat vector; ListedSpace, the listed nodes of a per-node grid vector (the
// others are neither read nor written). Inner products are summed in fixed chunks of kDotChunk consecutive
// indices, then the chunks' sums in order, so the iterates are the same bits for any thread count (an OpenMP
// reduction adds per-thread partial sums; the MPM's promise, docs/mpm.md).
#pragma once
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "rheompm/real.hpp"

namespace rheompm {

inline constexpr int64_t kDotChunk = 4096;  // indices per chunk of a deterministic inner product

// body(i) for each node of a list, in parallel: for per-node work, which then gives the same values
// for any thread count (the multigrid's and the heat solve's passes over their nodes).
// Lists shorter than kParallelNodes run on one thread (the fork would cost more than the work).
inline constexpr long kParallelNodes = 1024;
template <class Body>
void for_each_listed(const std::vector<int>& nodes, Body&& body) {
  const long m = long(nodes.size());
#pragma omp parallel for schedule(static) if (m >= kParallelNodes)
  for (long t = 0; t < m; ++t) body(size_t(nodes[t]));
}

inline Real deterministic_dot(const std::vector<Real>& a, const std::vector<Real>& b, std::vector<Real>& partial) {
  const int64_t n = int64_t(a.size()), chunks = (n + kDotChunk - 1) / kDotChunk;
  partial.assign(size_t(chunks), 0);
#pragma omp parallel for schedule(static)
  for (int64_t c = 0; c < chunks; ++c) {
    Real s = 0;
    for (int64_t i = c * kDotChunk; i < std::min(n, (c + 1) * kDotChunk); ++i) s += a[i] * b[i];
    partial[c] = s;
  }
  Real s = 0;
  for (const Real v : partial) s += v;
  return s;
}

// Entries 0 .. n-1 of flat vectors.
struct DenseSpace {
  int64_t n;
  std::vector<Real>& partial;  // the inner products' chunk sums
  template <class Body>
  void for_each(Body&& body) const {
#pragma omp parallel for schedule(static)
    for (int64_t i = 0; i < n; ++i) body(size_t(i));
  }
  Real dot(const std::vector<Real>& a, const std::vector<Real>& b) const { return deterministic_dot(a, b, partial); }
};

// The listed nodes of per-node grid vectors (storage indices, in increasing row-major order); every other
// entry is left as it is. chunk_start: the list offsets where each chunk of kDotChunk consecutive row-major
// node indices starts (listed_dot_chunks), plus the list's length, so that a sum is the same as one over
// every node with the others 0, whichever nodes are listed and however the storage is laid out.
struct ListedSpace {
  const std::vector<int>& nodes;
  const std::vector<size_t>& chunk_start;
  std::vector<Real>& partial;
  template <class Body>
  void for_each(Body&& body) const {
    for_each_listed(nodes, body);
  }
  template <class Vec>
  Real dot(const Vec& a, const Vec& b) const {
    const long chunks = long(chunk_start.size()) - 1;
    partial.resize(size_t(chunks));
#pragma omp parallel for schedule(static) if (long(nodes.size()) >= kParallelNodes)
    for (long c = 0; c < chunks; ++c) {
      Real s = 0;
      for (size_t t = chunk_start[c]; t < chunk_start[c + 1]; ++t) s += a[nodes[t]] * b[nodes[t]];
      partial[c] = s;
    }
    Real s = 0;
    for (long c = 0; c < chunks; ++c) s += partial[c];
    return s;
  }
};

// ListedSpace's chunk_start for a list whose row-major node indices are row_major (increasing) on a grid of
// `total` nodes.
inline std::vector<size_t> listed_dot_chunks(const std::vector<size_t>& row_major, size_t total) {
  const size_t chunks = (total + size_t(kDotChunk) - 1) / size_t(kDotChunk);
  std::vector<size_t> start(chunks + 1, row_major.size());
  for (size_t c = 0, t = 0; c < chunks; ++c) {
    while (t < row_major.size() && row_major[t] < c * size_t(kDotChunk)) ++t;
    start[c] = t;
  }
  return start;
}

struct KrylovInfo {
  int iterations = 0;
  // ||b - A x|| / reference at return: the recursive residual, or the recomputed one (true_residual);
  // 0 when the initial residual was within abs_floor.
  Real residual = 0;
  Real initial = 0;  // ||b - A x0||
  bool converged = true;
};

struct KrylovControl {
  Real tol = 0;         // stop at ||r|| / reference <= tol ...
  int max_iter = 0;
  Real abs_floor = 0;   // ... or at ||r|| <= abs_floor
  Real reference = 0;   // the norm tol is relative to (||b||, say); 0: the initial residual ||b - A x0||
  bool zero_guess = false;     // x starts at 0 whatever it holds (and the product A x0 is skipped)
  bool true_residual = false;  // after iterating, report ||b - A x|| recomputed (r then holds it)
  std::vector<Real>* history = nullptr;  // if given, appended the relative residual after each iteration
};

// Scratch vectors of one solve, kept so that a step does not allocate.
template <class Vec = std::vector<Real>>
struct KrylovWork {
  Vec r, z, p, Ap;
  std::vector<Real> partial;  // the index space's chunk sums
};

// Solves A x = b over the space from x (or 0: zero_guess) until the relative residual ||r|| / reference is
// at most tol, ||r|| is at most abs_floor, or max_iter iterations; not converged also where p A p is not
// positive (A not positive definite, or breakdown). The passes visit only the space's entries; b, x and the
// work vectors must have one slot per storage index.
template <class Space, class Vec, class Op, class Prec>
KrylovInfo pcg(const Space& space, Op&& apply_A, Prec&& apply_Minv, const Vec& b, Vec& x,
               const KrylovControl& control, KrylovWork<Vec>& w) {
  for (Vec* v : {&w.r, &w.z, &w.p, &w.Ap}) v->resize(b.size());
  Vec &r = w.r, &z = w.z, &p = w.p, &Ap = w.Ap;
  const auto residual_of_x = [&] {
    apply_A(x, Ap);
    space.for_each([&](size_t i) { r[i] = b[i] - Ap[i]; });
  };
  if (control.zero_guess) {
    space.for_each([&](size_t i) {
      x[i] = 0;
      r[i] = b[i];
    });
  } else {
    residual_of_x();
  }
  KrylovInfo info;
  const Real r0 = std::sqrt(space.dot(r, r));
  info.initial = r0;
  if (!(r0 > control.abs_floor)) return info;
  const Real reference = control.reference > 0 ? control.reference : r0;
  info.residual = r0 / reference;
  if (control.reference > 0 && info.residual <= control.tol) return info;
  apply_Minv(r, z);
  space.for_each([&](size_t i) { p[i] = z[i]; });
  Real rz = space.dot(r, z);
  info.converged = false;
  for (int it = 1; it <= control.max_iter; ++it) {
    apply_A(p, Ap);
    const Real pAp = space.dot(p, Ap);
    if (!(pAp > 0)) break;
    const Real alpha = rz / pAp;
    space.for_each([&](size_t i) {
      x[i] += alpha * p[i];
      r[i] -= alpha * Ap[i];
    });
    info.iterations = it;
    const Real rn = std::sqrt(space.dot(r, r));
    info.residual = rn / reference;
    if (control.history) control.history->push_back(info.residual);
    if (info.residual <= control.tol || rn <= control.abs_floor) {
      info.converged = true;
      break;
    }
    apply_Minv(r, z);
    const Real rz_new = space.dot(r, z);
    const Real beta = rz_new / rz;
    rz = rz_new;
    space.for_each([&](size_t i) { p[i] = z[i] + beta * p[i]; });
  }
  if (control.true_residual) {
    residual_of_x();
    info.residual = std::sqrt(space.dot(r, r)) / reference;
  }
  return info;
}

}  // namespace rheompm
