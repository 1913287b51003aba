// Several walls acting on one grid node (an edge or corner of the domain, a wall meeting the ground):
// the node's velocity is projected onto the velocities every wall allows at once.
//   sticky anywhere: v = 0;
//   slip: v . n_k = 0 for each slip wall (the normals' span is projected out, Gram-Schmidt, so the
//         result is exact for any normals; for orthogonal walls it equals sequential projection);
//   separate: v . n_k >= 0, the walls v points into become equalities; an active set grown until no
//         wall is entered (exact for orthogonal or parallel normals, the domain's walls and ground).
// Coulomb friction of the separate walls: the tangential speed left drops by sum_k mu_k |v0 . n_k| over
// the walls entered (the single-wall rule |dv_t| <= mu |dv_n| of contact_velocity, summed).
// Header-only, no allocation.
#pragma once
#include <algorithm>
#include <cmath>

#include "rheompm/collider.hpp"
#include "rheompm/real.hpp"

namespace rheompm {

constexpr int kMaxWallsPerNode = 16;

// normals: 3 per wall, unit, pointing into the liquid. with_friction = false ignores friction (used for
// the initial accelerations, as contact_velocity is called there with friction 0).
RHEOMPM_HD void constrain_at_walls(int count, const int* type, const Real* friction, const Real* normals,
                                   bool with_friction, Real v[3]) {
  if (count <= 0) return;
  for (int k = 0; k < count; ++k)
    if (type[k] == kContactSticky) {
      v[0] = v[1] = v[2] = 0;
      return;
    }
  const Real v0[3] = {v[0], v[1], v[2]};
  bool active[kMaxWallsPerNode];
  for (int k = 0; k < count; ++k) active[k] = type[k] == kContactSlip;
  for (int round = 0; round <= count; ++round) {
    // v = v0 minus its projection on the span of the active normals (orthonormal basis e).
    Real e[3][3];
    int ne = 0;
    for (int k = 0; k < count && ne < 3; ++k) {
      if (!active[k]) continue;
      Real u[3] = {normals[3 * k], normals[3 * k + 1], normals[3 * k + 2]};
      for (int b = 0; b < ne; ++b) {
        const Real d = u[0] * e[b][0] + u[1] * e[b][1] + u[2] * e[b][2];
        for (int a = 0; a < 3; ++a) u[a] -= d * e[b][a];
      }
      const Real len = std::sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]);
      if (len < Real(1e-6)) continue;  // in the span already (a repeated or parallel wall)
      for (int a = 0; a < 3; ++a) e[ne][a] = u[a] / len;
      ++ne;
    }
    for (int a = 0; a < 3; ++a) v[a] = v0[a];
    for (int b = 0; b < ne; ++b) {
      const Real d = v[0] * e[b][0] + v[1] * e[b][1] + v[2] * e[b][2];
      for (int a = 0; a < 3; ++a) v[a] -= d * e[b][a];
    }
    bool grew = false;
    for (int k = 0; k < count; ++k) {
      if (active[k] || type[k] != kContactSeparate) continue;
      const Real vn = v[0] * normals[3 * k] + v[1] * normals[3 * k + 1] + v[2] * normals[3 * k + 2];
      if (vn < 0) active[k] = grew = true;
    }
    if (!grew) break;
  }
  if (!with_friction) return;
  Real budget = 0;
  for (int k = 0; k < count; ++k) {
    if (!active[k] || type[k] != kContactSeparate || !(friction[k] > 0)) continue;
    const Real vn = v0[0] * normals[3 * k] + v0[1] * normals[3 * k + 1] + v0[2] * normals[3 * k + 2];
    budget += friction[k] * std::max(Real(0), -vn);
  }
  if (!(budget > 0)) return;
  const Real speed = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
  const Real scale = speed > 0 ? std::max(Real(0), 1 - budget / speed) : Real(0);
  for (int a = 0; a < 3; ++a) v[a] *= scale;
}

}  // namespace rheompm
