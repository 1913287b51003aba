// Solid angles for the generalized winding number w(q) = (1 / 4 pi) sum of the triangles' signed solid
// angles seen from q (Jacobson et al. 2013): 1 inside a closed, outward-oriented mesh, 0 outside, and
// close to those values near small holes, where a ray-parity test flips.
#pragma once
#include <cmath>
#include "rheompm/mat3.hpp"

namespace rheompm {

RHEOMPM_HD Vec3 cross(Vec3 a, Vec3 b) {
  return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}

// Signed solid angle of the triangle (a, b, c), given relative to the viewpoint (Van Oosterom & Strackee
// 1983); positive when the viewpoint is behind the triangle's counter-clockwise face. atan2 keeps the full
// (-2 pi, 2 pi) range, which the plain arctan of the paper's formula folds.
RHEOMPM_HD Real triangle_solid_angle(Vec3 a, Vec3 b, Vec3 c) {
  const Real la = std::sqrt(dot(a, a)), lb = std::sqrt(dot(b, b)), lc = std::sqrt(dot(c, c));
  const Real det = dot(a, cross(b, c));
  const Real den = la * lb * lc + dot(a, b) * lc + dot(b, c) * la + dot(c, a) * lb;
  return 2 * std::atan2(det, den);
}

// Far-field solid angle of a cluster of triangles seen from offset -d of its centre p (d = p - q): the
// first two Taylor terms of Barill et al. 2018, eq. 8. n = sum of area vectors a_t n_t (the dipole) and
// c = sum of a_t n_t (x_t - p)^T over the triangles' centroids x_t, which is exact for the linear term
// because the centroid is the mean of x over a triangle.
RHEOMPM_HD Real far_solid_angle(Vec3 n, const Mat3& c, Vec3 d) {
  const Real r2 = dot(d, d), r = std::sqrt(r2), inv3 = 1 / (r2 * r);
  Real dcd = 0;
  for (int i = 0; i < 3; ++i) {
    const Real di = i == 0 ? d.x : (i == 1 ? d.y : d.z);
    dcd += di * (c(i, 0) * d.x + c(i, 1) * d.y + c(i, 2) * d.z);
  }
  const Real trace_c = c(0, 0) + c(1, 1) + c(2, 2);
  return dot(n, d) * inv3 + trace_c * inv3 - 3 * dcd * inv3 / r2;
}

}  // namespace rheompm
