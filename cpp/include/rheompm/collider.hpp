// Rigid colliders as signed distance functions: phi < 0 inside the solid, |grad phi| ~ 1, evaluated in
// the collider's own frame. Shapes: box, sphere, cylinder (axis y), a surface of revolution about y
// given by a meridian polyline (r, y), and a sampled lattice (meshes). Modifiers: a shell of a given
// thickness around the surface, and inversion (the solid is the outside: a container).
// Header-only and free of allocation: the lattice and profile data are borrowed pointers.
#pragma once
#include <algorithm>
#include <cmath>
#include <limits>

#include "rheompm/real.hpp"

namespace rheompm {

enum ColliderShape : int { kColliderBox = 0, kColliderSphere = 1, kColliderCylinder = 2, kColliderRevolve = 3,
                           kColliderLattice = 4 };

struct ColliderGeometry {
  int shape = kColliderBox;
  Real half[3] = {0, 0, 0};     // box: half extents
  Real radius = 0;              // sphere, cylinder
  Real half_height = 0;         // cylinder
  const Real* profile = nullptr;  // revolve: (r, y) pairs
  int profile_points = 0;
  bool profile_closed = false;  // closed: a solid of revolution (signed); open: a sheet (unsigned)
  const Real* lattice = nullptr;  // lattice: phi at origin + spacing * (i, j, k), k fastest
  int dims[3] = {0, 0, 0};
  Real lattice_origin[3] = {0, 0, 0};
  Real spacing = 1;
  Real thickness = 0;  // > 0: the solid is the shell |phi| <= thickness / 2
  bool invert = false;
};

namespace detail {

RHEOMPM_HD Real length3(Real x, Real y, Real z) { return std::sqrt(x * x + y * y + z * z); }

// Box [-h, h]^3: exact Euclidean distance outside, minus the distance to the nearest face inside.
RHEOMPM_HD Real sdf_box(const Real p[3], const Real h[3]) {
  const Real q[3] = {std::abs(p[0]) - h[0], std::abs(p[1]) - h[1], std::abs(p[2]) - h[2]};
  const Real outside = length3(std::max(q[0], Real(0)), std::max(q[1], Real(0)), std::max(q[2], Real(0)));
  return outside + std::min(std::max(q[0], std::max(q[1], q[2])), Real(0));
}

// Finite cylinder about y, |y| <= hh, r <= radius.
RHEOMPM_HD Real sdf_cylinder(const Real p[3], Real radius, Real hh) {
  const Real dr = std::sqrt(p[0] * p[0] + p[2] * p[2]) - radius, dy = std::abs(p[1]) - hh;
  const Real outside = std::hypot(std::max(dr, Real(0)), std::max(dy, Real(0)));
  return outside + std::min(std::max(dr, dy), Real(0));
}

// Distance in the meridian half-plane from (r, y) to the profile polyline; for a closed profile,
// negative inside (crossing-number test). The 3D distance to a surface of revolution equals it.
// Closing segments on the axis (r = 0 at both ends) bound the region but are not surfaces.
RHEOMPM_HD Real sdf_revolve(const Real p[3], const Real* pts, int n, bool closed) {
  const Real r = std::sqrt(p[0] * p[0] + p[2] * p[2]), y = p[1];
  Real d2 = std::numeric_limits<Real>::max();
  bool inside = false;
  const int segments = closed ? n : n - 1;
  for (int s = 0; s < segments; ++s) {
    const Real ar = pts[2 * s], ay = pts[2 * s + 1];
    const int e = (s + 1) % n;
    const Real br = pts[2 * e], by = pts[2 * e + 1];
    const Real er = br - ar, ey = by - ay, len2 = er * er + ey * ey;
    const Real t = len2 > 0 ? std::clamp(((r - ar) * er + (y - ay) * ey) / len2, Real(0), Real(1)) : Real(0);
    const Real dr = r - (ar + t * er), dy = y - (ay + t * ey);
    if (ar > 0 || br > 0) d2 = std::min(d2, dr * dr + dy * dy);  // a segment on the axis is no surface
    if (closed && ((ay > y) != (by > y)) && r < ar + (y - ay) * er / ey) inside = !inside;
  }
  const Real d = std::sqrt(d2);
  return inside ? -d : d;
}

// Trilinear interpolation of the lattice, clamped to it; outside its box the distance to the box is
// added, so phi keeps growing away from the lattice (it is a bound, not exact, there).
RHEOMPM_HD Real sdf_lattice(const Real p[3], const ColliderGeometry& g) {
  Real u[3], extra2 = 0;
  int i0[3];
  for (int a = 0; a < 3; ++a) {
    const Real top = Real(g.dims[a] - 1);
    Real x = (p[a] - g.lattice_origin[a]) / g.spacing;
    if (x < 0) extra2 += x * x, x = 0;
    if (x > top) extra2 += (x - top) * (x - top), x = top;
    i0[a] = std::min(static_cast<int>(x), g.dims[a] - 2);
    u[a] = x - i0[a];
  }
  Real phi = 0;
  for (int di = 0; di < 2; ++di)
    for (int dj = 0; dj < 2; ++dj)
      for (int dk = 0; dk < 2; ++dk) {
        const Real w = (di ? u[0] : 1 - u[0]) * (dj ? u[1] : 1 - u[1]) * (dk ? u[2] : 1 - u[2]);
        const size_t idx = (size_t(i0[0] + di) * g.dims[1] + (i0[1] + dj)) * g.dims[2] + (i0[2] + dk);
        phi += w * g.lattice[idx];
      }
  return phi + std::sqrt(extra2) * g.spacing;
}

}  // namespace detail

// Signed distance of a point given in the collider's frame.
RHEOMPM_HD Real collider_sdf(const ColliderGeometry& g, const Real p[3]) {
  Real phi = 0;
  switch (g.shape) {
    case kColliderBox: phi = detail::sdf_box(p, g.half); break;
    case kColliderSphere: phi = detail::length3(p[0], p[1], p[2]) - g.radius; break;
    case kColliderCylinder: phi = detail::sdf_cylinder(p, g.radius, g.half_height); break;
    case kColliderRevolve: phi = detail::sdf_revolve(p, g.profile, g.profile_points, g.profile_closed); break;
    default: phi = detail::sdf_lattice(p, g); break;
  }
  if (g.thickness > 0) phi = std::abs(phi) - g.thickness / 2;
  return g.invert ? -phi : phi;
}

// Unit outward normal (grad phi by central differences of step h); zero where the gradient vanishes.
RHEOMPM_HD void collider_normal(const ColliderGeometry& g, const Real p[3], Real h, Real n[3]) {
  Real len2 = 0;
  for (int a = 0; a < 3; ++a) {
    Real lo[3] = {p[0], p[1], p[2]}, hi[3] = {p[0], p[1], p[2]};
    lo[a] -= h;
    hi[a] += h;
    n[a] = collider_sdf(g, hi) - collider_sdf(g, lo);
    len2 += n[a] * n[a];
  }
  const Real inv = len2 > 0 ? 1 / std::sqrt(len2) : 0;
  for (int a = 0; a < 3; ++a) n[a] *= inv;
}

enum ContactType : int { kContactSticky = 0, kContactSlip = 1, kContactSeparate = 2 };

// The velocity a contact leaves, relative to the solid: sticky stops it; slip removes its normal
// part; separate removes the normal part only when it points into the solid and then slows the
// tangential slip by Coulomb friction mu |v_n|. n points out of the solid.
RHEOMPM_HD void contact_velocity(int type, Real friction, const Real n[3], Real v[3]) {
  if (type == kContactSticky) {
    v[0] = v[1] = v[2] = 0;
    return;
  }
  const Real vn = v[0] * n[0] + v[1] * n[1] + v[2] * n[2];
  if (type == kContactSeparate && vn >= 0) return;
  Real vt[3];
  for (int a = 0; a < 3; ++a) vt[a] = v[a] - vn * n[a];
  Real scale = 1;
  if (type == kContactSeparate && friction > 0) {
    const Real speed_t = detail::length3(vt[0], vt[1], vt[2]);
    scale = speed_t > 0 ? std::max(Real(0), 1 + friction * vn / speed_t) : 0;
  }
  for (int a = 0; a < 3; ++a) v[a] = scale * vt[a];
}

}  // namespace rheompm
