// Squared distance from a point to a triangle (the closest-feature case analysis of Ericson,
// "Real-Time Collision Detection", 5.1.5): used for the distance part of mesh collider fields.
#pragma once
#include "rheompm/mat3.hpp"

namespace rheompm {

RHEOMPM_HD Real point_triangle_distance2(Vec3 p, Vec3 a, Vec3 b, Vec3 c) {
  const Vec3 ab = b - a, ac = c - a, ap = p - a;
  const Real d1 = dot(ab, ap), d2 = dot(ac, ap);
  if (d1 <= 0 && d2 <= 0) return dot(ap, ap);  // vertex a
  const Vec3 bp = p - b;
  const Real d3 = dot(ab, bp), d4 = dot(ac, bp);
  if (d3 >= 0 && d4 <= d3) return dot(bp, bp);  // vertex b
  const Vec3 cp = p - c;
  const Real d5 = dot(ab, cp), d6 = dot(ac, cp);
  if (d6 >= 0 && d5 <= d6) return dot(cp, cp);  // vertex c
  const Real vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) {  // edge ab
    const Vec3 e = ap - (d1 / (d1 - d3)) * ab;
    return dot(e, e);
  }
  const Real vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) {  // edge ac
    const Vec3 e = ap - (d2 / (d2 - d6)) * ac;
    return dot(e, e);
  }
  const Real va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {  // edge bc
    const Vec3 e = bp - ((d4 - d3) / ((d4 - d3) + (d5 - d6))) * (c - b);
    return dot(e, e);
  }
  const Real denom = 1 / (va + vb + vc);  // inside the face
  const Vec3 e = ap - (vb * denom) * ab - (vc * denom) * ac;
  return dot(e, e);
}

}  // namespace rheompm
