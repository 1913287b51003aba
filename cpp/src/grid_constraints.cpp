// Boundary and collider constraints shared by every scheme: domain walls (all walls containing a node
// act: walls.hpp), ghost nodes, rigid colliders (poses, contact, friction), and the particles' clamp
// to the domain and push out of colliders.
#include <omp.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <map>
#include <stdexcept>
#include <string>

#include "mpm_solver.hpp"
#include "rheompm/bspline.hpp"
#include "rheompm/walls.hpp"
#include "solver_internal.hpp"

namespace rheompm {

// The same for the nodes inside a collider (after mark_collider_nodes): v^n relative to the solid's
// velocity and a^n (the solid's acceleration taken as zero) lose what the contact forbids, so a sticky
// node's displacement is the solid's own, l1 dt v_s.
void MpmState::constrain_collider_state(Real dt) {
  if (colliders_.empty()) return;
  const Real c_v = params.dynamics.W1L4 * dt;
  for_each_active_node([&](size_t i, Node& n) {
    const int c = collider_of_[i];
    if (!c || n.m <= 0) return;
    const Collider& col = colliders_[c - 1];
    const Real xi[3] = {node_position(i, 0), node_position(i, 1), node_position(i, 2)};
    Real normal[3], vc[3], rel[3];
    col.sdf(xi, Real(0.5) * grid_.dx, normal);
    col.velocity_at(xi, vc);
    for (int a = 0; a < 3; ++a) rel[a] = n.v[a] - vc[a];
    contact_velocity(col.type, 0, normal, rel);
    contact_velocity(col.type, 0, normal, n.a);
    for (int a = 0; a < 3; ++a) {
      n.v[a] = vc[a] + rel[a];
      n.v_pred[a] = n.v[a] + c_v * n.a[a];
    }
  });
}

// Part of normalize: the nodal v^n and a^n (and so v~, and the displacement that moves particles and
// updates F) satisfy the walls too, not only v^{n+1}: wall nodes lose what their walls forbid (no
// friction: that acts in the update), ghosts mirror their images. Otherwise the stress phase sees a
// velocity through the wall, and the wall nodes move by 0.47 dt v_n (rho_inf = 0.5) while their new
// velocity is held at zero.
void MpmState::constrain_grid_state(Real dt) {
  if (boundaries_.empty()) return;
  const Real c_v = params.dynamics.W1L4 * dt;
  for_each_active_node([&](size_t i, Node& n) {
    if (!wall_set_of_[i] || ghost_of_[i] || n.m <= 0) return;
    constrain_node(i, false, n.v);
    constrain_node(i, false, n.a);
    for (int a = 0; a < 3; ++a) n.v_pred[a] = n.v[a] + c_v * n.a[a];
  });
  if (ghosts_.empty()) return;
  for_each_active_node([&](size_t i, Node& n) {
    if (!ghost_of_[i] || n.m <= 0) return;
    const Ghost& gh = ghosts_[ghost_of_[i] - 1];
    const Node& im = nodes_[gh.mirror];
    for (int a = 0; a < 3; ++a) {
      if (gh.sign[a] != 0) {
        n.v[a] = im.m > 0 ? gh.sign[a] * im.v[a] : Real(0);
        n.a[a] = im.m > 0 ? gh.sign[a] * im.a[a] : Real(0);
      }
      n.v_pred[a] = n.v[a] + c_v * n.a[a];
    }
  });
}

// ---- colliders ----------------------------------------------------------------------------------
Real Collider::sdf(const Real x[3], Real h, Real* normal) const {
  const Real d[3] = {x[0] - t[0], x[1] - t[1], x[2] - t[2]};
  Real p[3];
  for (int a = 0; a < 3; ++a) p[a] = R[a] * d[0] + R[3 + a] * d[1] + R[6 + a] * d[2];  // R^T d
  const Real phi = collider_sdf(geometry, p);
  if (normal) {
    Real nl[3];
    collider_normal(geometry, p, h, nl);
    for (int a = 0; a < 3; ++a) normal[a] = R[3 * a] * nl[0] + R[3 * a + 1] * nl[1] + R[3 * a + 2] * nl[2];
  }
  return phi;
}

void Collider::velocity_at(const Real x[3], Real out[3]) const {
  const Real r[3] = {x[0] - t[0], x[1] - t[1], x[2] - t[2]};
  out[0] = v[0] + omega[1] * r[2] - omega[2] * r[1];
  out[1] = v[1] + omega[2] * r[0] - omega[0] * r[2];
  out[2] = v[2] + omega[0] * r[1] - omega[1] * r[0];
}

size_t MpmState::add_collider(Collider c) {
  if (colliders_.size() >= 254) throw std::invalid_argument("at most 254 colliders");
  colliders_.push_back(std::move(c));
  for (Collider& col : colliders_) col.attach_data();  // the vector may have moved them
  collider_of_.resize(nodes_.size());  // zeros: colliders are added before the first step
  return colliders_.size() - 1;
}

void MpmState::set_collider_pose(size_t index, const Real R[9], const Real t[3], const Real v[3],
                               const Real omega[3]) {
  if (index >= colliders_.size()) throw std::out_of_range("no collider " + std::to_string(index));
  Collider& c = colliders_[index];
  std::copy(R, R + 9, c.R);
  std::copy(t, t + 3, c.t);
  std::copy(v, v + 3, c.v);
  std::copy(omega, omega + 3, c.omega);
}

// Part of normalize: each node with mass takes the first collider whose solid contains it (phi <= 0).
void MpmState::mark_collider_nodes() {
  if (colliders_.empty()) return;
  for_each_active_node([&](size_t i, Node& n) {
    collider_of_[i] = 0;
    if (n.m <= 0) return;
    const Real xi[3] = {node_position(i, 0), node_position(i, 1), node_position(i, 2)};
    for (size_t c = 0; c < colliders_.size(); ++c) {
      const Collider& col = colliders_[c];
      const Real r = std::sqrt((xi[0] - col.t[0]) * (xi[0] - col.t[0]) + (xi[1] - col.t[1]) * (xi[1] - col.t[1]) +
                               (xi[2] - col.t[2]) * (xi[2] - col.t[2]));
      if (r > col.bound_radius + grid_.dx) continue;
      if (col.sdf(xi, 0) <= 0) {
        collider_of_[i] = static_cast<uint8_t>(c + 1);
        return;
      }
    }
  });
}

// Ghost nodes: nodes strictly outside some wall, every such wall sticky or slip, axis-aligned and on a
// node plane (the domain's walls; a ground plane between node planes has none). A ghost holds the
// mirror image of the velocity at the node reflected through those walls: odd in every component for a
// sticky wall (sign -1 each; the reflections compose), odd in the normal component for a slip wall,
// whose ghosts keep their own tangential velocity (sign 0), so that a slip wall exerts no tangential force
// and the tangential momentum stays exact. Setting it to zero instead (the constraint
// at the wall itself) bends the velocity field within 1.5 cells of the wall: a linear shear profile
// is no longer reproduced, the first particles move faster than the wall allows, APIC's C_p there is
// too small, and the error recurs each step, so it acts as a viscosity growing as 1/dt
// (docs/derivations.md, "Walls").
void MpmState::find_ghost_nodes() {
  ghost_of_.reset(n_);
  ghosts_.clear();
  const auto outside = [&](const Boundary& w, const int c[3], int& axis, int& plane) {
    axis = -1;
    for (int a = 0; a < 3; ++a)
      if (std::abs(std::abs(w.normal[a]) - 1) < Real(1e-9)) axis = a;
    const Real d = (grid_origin_[0] + c[0] * grid_.dx - w.point[0]) * w.normal[0] +
                   (grid_origin_[1] + c[1] * grid_.dx - w.point[1]) * w.normal[1] +
                   (grid_origin_[2] + c[2] * grid_.dx - w.point[2]) * w.normal[2];
    plane = -1;
    if (axis >= 0) {
      const Real q = (w.point[axis] - grid_origin_[axis]) * inv_dx_;
      if (std::abs(q - std::round(q)) < Real(1e-6)) plane = int(std::lround(q));
    }
    return d < -Real(1e-9) * grid_.dx;
  };
  for (int i = 0; i < n_[0]; ++i)
    for (int j = 0; j < n_[1]; ++j)
      for (int k = 0; k < n_[2]; ++k) {
        const int c[3] = {i, j, k};
        int mirror[3] = {i, j, k};
        Real sign[3] = {1, 1, 1};
        bool any = false, ok = true, sticky = false;
        for (const Boundary& w : boundaries_) {
          int axis, plane;
          if (!outside(w, c, axis, plane)) continue;
          any = true;
          if (w.type == kContactSeparate || axis < 0 || plane < 0) {
            ok = false;
            break;
          }
          mirror[axis] = 2 * plane - c[axis];
          sticky = sticky || w.type == kContactSticky;
          for (int a = 0; a < 3; ++a)
            if (w.type == kContactSticky || a == axis) sign[a] = -sign[a];
        }
        if (!any || !ok) continue;
        if (!sticky)
          for (int a = 0; a < 3; ++a)
            if (sign[a] > 0) sign[a] = 0;  // tangential to every slip wall here: the ghost's own
        // A ghost of a slip wall that lies on another slip wall's plane (the edges where side walls meet, e.g.
        // beyond x_min on the z_max plane) is held by that wall as well: its normal component, its own
        // otherwise, mirrors the image, which lies on the same plane and has none.
        for (const Boundary& w : boundaries_) {
          int axis, plane;
          if (w.type != kContactSlip || outside(w, c, axis, plane) || axis < 0 || plane != c[axis]) continue;
          if (sign[axis] == 0) sign[axis] = 1;
        }
        for (int a = 0; a < 3; ++a) ok = ok && mirror[a] >= 0 && mirror[a] < n_[a];
        if (!ok) continue;
        for (const Boundary& w : boundaries_) {  // the image must be inside (or on) every wall
          int axis, plane;
          ok = ok && !outside(w, mirror, axis, plane);
        }
        if (!ok) continue;
        ghosts_.push_back({static_cast<uint32_t>(node_index(mirror[0], mirror[1], mirror[2])), {sign[0], sign[1], sign[2]}});
        ghost_of_.set(node_index(i, j, k), static_cast<uint32_t>(ghosts_.size()));
      }
}

// The velocity (or acceleration) v of node i projected onto what every wall containing it allows.
void MpmState::constrain_node(size_t i, bool with_friction, Real v[3]) const {
  const uint16_t set = wall_set_of_[i];
  const uint32_t first = wall_set_start_[set], count = wall_set_start_[set + 1] - first;
  int type[kMaxWallsPerNode];
  Real friction[kMaxWallsPerNode], normals[3 * kMaxWallsPerNode];
  for (uint32_t k = 0; k < count; ++k) {
    const Boundary& w = boundaries_[wall_set_walls_[first + k]];
    type[k] = w.type;
    friction[k] = w.friction;
    for (int a = 0; a < 3; ++a) normals[3 * k + a] = w.normal[a];
  }
  constrain_at_walls(int(count), type, friction, normals, with_friction, v);
}

void MpmState::constrain_contacts(size_t i, Real v[3]) const {
  if (wall_set_of_[i]) constrain_node(i, true, v);
  const int c = colliders_.empty() ? 0 : collider_of_[i];
  if (!c) return;
  const Collider& col = colliders_[c - 1];
  const Real xi[3] = {node_position(i, 0), node_position(i, 1), node_position(i, 2)};
  Real normal[3], vc[3];
  col.sdf(xi, Real(0.5) * grid_.dx, normal);
  col.velocity_at(xi, vc);
  for (int a = 0; a < 3; ++a) v[a] -= vc[a];
  contact_velocity(col.type, col.friction, normal, v);
  for (int a = 0; a < 3; ++a) v[a] += vc[a];
}

// ---- phase: walls, ground and colliders ---------------------------------------------------------
// The node's new velocity v^{n+1} = v + l4 dt a + l5 dt (abar - a)/W1L6 is constrained, and abar is
// replaced by the value that produces the constrained velocity, so that every particle update
// (PIC, FLIP, positions) sees the wall. A collider constrains the velocity relative to its own
// velocity at the node, with its outward normal there, after the walls.
void MpmState::apply_boundaries(Real dt) {
  PhaseTimer timer(phase_seconds_, kBoundaries);
  if (boundaries_.empty() && colliders_.empty()) return;
  const Gs4Second& g = params.dynamics;
  for_each_active_node([&](size_t i, Node& n) {
    const int b = wall_set_of_[i];
    const int c = colliders_.empty() ? 0 : collider_of_[i];
    if ((b == 0 && c == 0) || n.m <= 0 || ghost_of_[i]) return;
    Real vn[3];
    for (int a = 0; a < 3; ++a)
      vn[a] = n.v[a] + g.l4 * dt * n.a[a] + g.l5 * dt * gs4_acceleration_increment(g, n.abar[a], n.a[a]);
    constrain_contacts(i, vn);
    for (int a = 0; a < 3; ++a)
      n.abar[a] = n.a[a] + g.W1L6 * (vn[a] - n.v[a] - g.l4 * dt * n.a[a]) / (g.l5 * dt);
  });
  if (ghosts_.empty()) return;
  // Ghosts take the reflected new velocity of their image (final: images are not ghosts).
  for_each_active_node([&](size_t i, Node& n) {
    if (!ghost_of_[i] || n.m <= 0) return;
    const Ghost& gh = ghosts_[ghost_of_[i] - 1];
    const Node& im = nodes_[gh.mirror];
    for (int a = 0; a < 3; ++a) {
      if (gh.sign[a] == 0) continue;  // the ghost's own (unconstrained) tangential velocity
      const Real v_image = im.m > 0 ? im.v[a] + g.l4 * dt * im.a[a] + g.l5 * dt * gs4_acceleration_increment(g, im.abar[a], im.a[a]) : Real(0);
      const Real vn = gh.sign[a] * v_image;
      n.abar[a] = n.a[a] + g.W1L6 * (vn - n.v[a] - g.l4 * dt * n.a[a]) / (g.l5 * dt);
    }
  });
}

// ---- phase: keep particles inside the domain; count the clamps ---------------------------------
void MpmState::clamp_to_domain(StepReport& report) {
  PhaseTimer timer(phase_seconds_, kCollide);
  const size_t np = particles.size();
  int64_t clamped = 0;
#pragma omp parallel for schedule(dynamic, kParticleChunk) reduction(+ : clamped)
  for (int64_t p = 0; p < int64_t(np); ++p) {
    bool moved = false;
    for (int a = 0; a < 3; ++a) {
      Real& x = particles.x[3 * p + a];
      const Real lo = grid_.origin[a], hi = grid_.origin[a] + grid_.size[a];
      if (x < lo || x > hi) {
        x = std::min(std::max(x, lo), hi);
        Real& v = particles.v[3 * p + a];
        if ((x == lo && v < 0) || (x == hi && v > 0)) v = 0;
        moved = true;
      }
    }
    clamped += moved;
  }
  report.clamped = clamped;
}

// Part of collide: a particle that ended inside a collider goes to its surface along the normal, and
// its velocity relative to the solid loses what points into it (sticky: takes the solid's velocity).
int64_t MpmState::push_out_of_colliders() {
  if (colliders_.empty()) return 0;
  PhaseTimer timer(phase_seconds_, kCollide);
  const int64_t np = int64_t(particles.size());
  int64_t pushed = 0;
#pragma omp parallel for schedule(dynamic, kParticleChunk) reduction(+ : pushed)
  for (int64_t p = 0; p < np; ++p) {
    Real* x = &particles.x[3 * p];
    for (const Collider& col : colliders_) {
      const Real r2 = (x[0] - col.t[0]) * (x[0] - col.t[0]) + (x[1] - col.t[1]) * (x[1] - col.t[1]) +
                      (x[2] - col.t[2]) * (x[2] - col.t[2]);
      if (r2 > col.bound_radius * col.bound_radius) continue;
      const Real phi = col.sdf(x, 0);
      if (!(phi < 0)) continue;
      Real normal[3];  // six more field evaluations, paid only by particles inside
      col.sdf(x, Real(0.5) * grid_.dx, normal);
      for (int a = 0; a < 3; ++a) x[a] -= phi * normal[a];
      Real vc[3], vrel[3];
      col.velocity_at(x, vc);
      for (int a = 0; a < 3; ++a) vrel[a] = particles.v[3 * p + a] - vc[a];
      contact_velocity(col.type, col.friction, normal, vrel);
      for (int a = 0; a < 3; ++a) particles.v[3 * p + a] = vc[a] + vrel[a];
      ++pushed;
    }
  }
  return pushed;
}

}  // namespace rheompm
