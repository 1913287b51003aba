// Fixed-size 3-vectors, 3x3 matrices and symmetric 3x3 tensors (xx, yy, zz, xy, xz, yz),
// value types with no allocation so they compile unchanged for CUDA.
#pragma once
#include <cmath>
#include "rheompm/real.hpp"

namespace rheompm {

struct Vec3 {
  Real x, y, z;
};
RHEOMPM_HD Vec3 operator+(Vec3 a, Vec3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
RHEOMPM_HD Vec3 operator-(Vec3 a, Vec3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
RHEOMPM_HD Vec3 operator*(Real s, Vec3 a) { return {s * a.x, s * a.y, s * a.z}; }
RHEOMPM_HD Real dot(Vec3 a, Vec3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }

// Row-major 3x3 matrix: m[3*i + j] = M_ij.
struct Mat3 {
  Real m[9];
  RHEOMPM_HD Real operator()(int i, int j) const { return m[3 * i + j]; }
  RHEOMPM_HD Real& operator()(int i, int j) { return m[3 * i + j]; }
};
RHEOMPM_HD Mat3 identity3() { return {{1, 0, 0, 0, 1, 0, 0, 0, 1}}; }
RHEOMPM_HD Mat3 zero3() { return {{0, 0, 0, 0, 0, 0, 0, 0, 0}}; }
RHEOMPM_HD Mat3 operator+(const Mat3& a, const Mat3& b) {
  Mat3 c;
  for (int e = 0; e < 9; ++e) c.m[e] = a.m[e] + b.m[e];
  return c;
}
RHEOMPM_HD Mat3 matmul(const Mat3& a, const Mat3& b) {
  Mat3 c;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      c(i, j) = a(i, 0) * b(0, j) + a(i, 1) * b(1, j) + a(i, 2) * b(2, j);
  return c;
}
RHEOMPM_HD Real det3(const Mat3& a) {
  return a(0, 0) * (a(1, 1) * a(2, 2) - a(1, 2) * a(2, 1)) -
         a(0, 1) * (a(1, 0) * a(2, 2) - a(1, 2) * a(2, 0)) +
         a(0, 2) * (a(1, 0) * a(2, 1) - a(1, 1) * a(2, 0));
}

// Symmetric tensor stored as (xx, yy, zz, xy, xz, yz).
struct Sym3 {
  Real s[6];
};
RHEOMPM_HD Sym3 zero_sym() { return {{0, 0, 0, 0, 0, 0}}; }
RHEOMPM_HD Sym3 identity_sym() { return {{1, 1, 1, 0, 0, 0}}; }
RHEOMPM_HD Real sym_at(const Sym3& a, int i, int j) {
  if (i == j) return a.s[i];
  const int k = i + j;  // (0,1)->1, (0,2)->2, (1,2)->3
  return a.s[2 + k];
}
RHEOMPM_HD Sym3 operator+(const Sym3& a, const Sym3& b) {
  Sym3 c;
  for (int k = 0; k < 6; ++k) c.s[k] = a.s[k] + b.s[k];
  return c;
}
RHEOMPM_HD Sym3 operator-(const Sym3& a, const Sym3& b) {
  Sym3 c;
  for (int k = 0; k < 6; ++k) c.s[k] = a.s[k] - b.s[k];
  return c;
}
RHEOMPM_HD Sym3 operator*(Real f, const Sym3& a) {
  Sym3 c;
  for (int k = 0; k < 6; ++k) c.s[k] = f * a.s[k];
  return c;
}
RHEOMPM_HD Real trace(const Sym3& a) { return a.s[0] + a.s[1] + a.s[2]; }
// tr(A.A) = A:A for symmetric A.
RHEOMPM_HD Real ddot(const Sym3& a, const Sym3& b) {
  return a.s[0] * b.s[0] + a.s[1] * b.s[1] + a.s[2] * b.s[2] +
         2 * (a.s[3] * b.s[3] + a.s[4] * b.s[4] + a.s[5] * b.s[5]);
}
// A.A for symmetric A (the result is symmetric).
RHEOMPM_HD Sym3 square(const Sym3& a) {
  const Real xx = a.s[0], yy = a.s[1], zz = a.s[2], xy = a.s[3], xz = a.s[4], yz = a.s[5];
  return {{xx * xx + xy * xy + xz * xz, xy * xy + yy * yy + yz * yz, xz * xz + yz * yz + zz * zz,
           xx * xy + xy * yy + xz * yz, xx * xz + xy * yz + xz * zz, xy * xz + yy * yz + yz * zz}};
}
// Symmetric part D = (L + L^T)/2 of a velocity gradient L_ij = du_i/dx_j.
RHEOMPM_HD Sym3 sym_part(const Mat3& L) {
  return {{L(0, 0), L(1, 1), L(2, 2), Real(0.5) * (L(0, 1) + L(1, 0)), Real(0.5) * (L(0, 2) + L(2, 0)),
           Real(0.5) * (L(1, 2) + L(2, 1))}};
}
// L - tr(L)/3 I: the volume-preserving part of a velocity gradient.
RHEOMPM_HD Mat3 isochoric_part(const Mat3& L) {
  Mat3 r = L;
  const Real third = (L(0, 0) + L(1, 1) + L(2, 2)) / 3;
  for (int a = 0; a < 3; ++a) r(a, a) -= third;
  return r;
}
// L.S + S.L^T, the rotation/stretch part of the upper-convected derivative (symmetric).
RHEOMPM_HD Sym3 convect(const Mat3& L, const Sym3& S) {
  Sym3 r;
  const int I[6] = {0, 1, 2, 0, 0, 1}, J[6] = {0, 1, 2, 1, 2, 2};
  for (int k = 0; k < 6; ++k) {
    const int i = I[k], j = J[k];
    Real v = 0;
    for (int m = 0; m < 3; ++m) v += L(i, m) * sym_at(S, m, j) + sym_at(S, i, m) * L(j, m);
    r.s[k] = v;
  }
  return r;
}
RHEOMPM_HD bool all_finite(const Sym3& a) {
  for (int k = 0; k < 6; ++k)
    if (!std::isfinite(a.s[k])) return false;
  return true;
}

}  // namespace rheompm
