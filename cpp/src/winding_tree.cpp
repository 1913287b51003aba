#include "winding_tree.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <stdexcept>
#include <string>

#include "rheompm/triangle_distance.hpp"
#include "rheompm/winding.hpp"

namespace rheompm {

namespace {
constexpr int kLeafSize = 8;
// The median split halves every node, so the depth is ~log2(triangles / kLeafSize); 64 levels cannot be
// reached by any mesh that fits in memory, and a fixed stack keeps the query allocation-free.
constexpr int kMaxDepth = 64;
constexpr Real kFourPi = Real(4 * M_PI);
}  // namespace

WindingTree::WindingTree(std::vector<Vec3> vertices, std::vector<std::array<int, 3>> faces)
    : vertices_(std::move(vertices)), faces_(std::move(faces)), order_(faces_.size()) {
  const long nv = long(vertices_.size());
  for (const auto& f : faces_)
    for (int v : f)
      if (v < 0 || v >= nv)
        throw std::invalid_argument("face index " + std::to_string(v) + " outside the " + std::to_string(nv) +
                                    " vertices");
  std::iota(order_.begin(), order_.end(), 0);
  if (!faces_.empty()) build(0, int(faces_.size()), 1);
}

int WindingTree::build(int first, int count, int level) {
  const int index = int(nodes_.size());
  nodes_.push_back({});
  Vec3 normal{0, 0, 0}, weighted{0, 0, 0}, mean{0, 0, 0};
  Real area = 0;
  Vec3 lo{INFINITY, INFINITY, INFINITY}, hi{-INFINITY, -INFINITY, -INFINITY};
  for (int k = first; k < first + count; ++k) {
    const auto& f = faces_[order_[k]];
    const Vec3 a = vertices_[f[0]], b = vertices_[f[1]], c = vertices_[f[2]];
    const Vec3 n = Real(0.5) * cross(b - a, c - a);
    const Vec3 centroid = Real(1.0 / 3.0) * (a + b + c);
    const Real ak = std::sqrt(dot(n, n));
    normal = normal + n;
    weighted = weighted + ak * centroid;
    mean = mean + centroid;
    area += ak;
    lo = {std::min(lo.x, centroid.x), std::min(lo.y, centroid.y), std::min(lo.z, centroid.z)};
    hi = {std::max(hi.x, centroid.x), std::max(hi.y, centroid.y), std::max(hi.z, centroid.z)};
  }
  // Degenerate (zero-area) clusters have no dipole; any centre inside them serves.
  const Vec3 centre = area > 0 ? (1 / area) * weighted : (Real(1) / Real(count)) * mean;
  Real radius2 = 0;
  Mat3 moment = zero3();
  for (int k = first; k < first + count; ++k) {
    const auto& f = faces_[order_[k]];
    const Vec3 a = vertices_[f[0]], b = vertices_[f[1]], c = vertices_[f[2]];
    const Vec3 n = Real(0.5) * cross(b - a, c - a);
    const Vec3 x = Real(1.0 / 3.0) * (a + b + c) - centre;
    const Real nv[3] = {n.x, n.y, n.z}, xv[3] = {x.x, x.y, x.z};
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) moment(i, j) += nv[i] * xv[j];
    for (int v : f) {
      const Vec3 d = vertices_[v] - centre;
      radius2 = std::max(radius2, dot(d, d));
    }
  }
  Node node{centre, normal, moment, std::sqrt(radius2), first, count, -1, -1};
  if (count > kLeafSize && level < kMaxDepth) {
    const Vec3 ext = hi - lo;
    const int axis = ext.x >= ext.y && ext.x >= ext.z ? 0 : (ext.y >= ext.z ? 1 : 2);
    auto key = [&](int t) {
      const auto& f = faces_[t];
      const Vec3 s = vertices_[f[0]] + vertices_[f[1]] + vertices_[f[2]];
      return axis == 0 ? s.x : (axis == 1 ? s.y : s.z);
    };
    const int half = count / 2;
    std::nth_element(order_.begin() + first, order_.begin() + first + half, order_.begin() + first + count,
                     [&](int s, int t) { return key(s) < key(t); });
    node.left = build(first, half, level + 1);
    node.right = build(first + half, count - half, level + 1);
  }
  nodes_[index] = node;
  return index;
}

Real WindingTree::winding_number(Vec3 q, Real beta) const {
  if (nodes_.empty()) return 0;
  int stack[kMaxDepth + 1];
  int top = 0;
  stack[top++] = 0;
  Real sum = 0;
  while (top > 0) {
    const Node& node = nodes_[stack[--top]];
    const Vec3 d = node.centre - q;
    const Real reach = beta * node.radius;  // inf * 0 is nan, which compares false: exact, as it must be
    if (dot(d, d) > reach * reach) {
      sum += far_solid_angle(node.area_normal, node.moment, d);
    } else if (node.left < 0) {
      for (int k = node.first; k < node.first + node.count; ++k) {
        const auto& f = faces_[order_[k]];
        sum += triangle_solid_angle(vertices_[f[0]] - q, vertices_[f[1]] - q, vertices_[f[2]] - q);
      }
    } else {
      stack[top++] = node.left;
      stack[top++] = node.right;
    }
  }
  return sum / kFourPi;
}

void WindingTree::winding_numbers(const Real* points, size_t n, Real beta, Real* out) const {
#pragma omp parallel for schedule(dynamic, 256)
  for (long i = 0; i < long(n); ++i)
    out[i] = winding_number({points[3 * i], points[3 * i + 1], points[3 * i + 2]}, beta);
}

Real WindingTree::distance(Vec3 q) const {
  if (nodes_.empty()) return INFINITY;
  int stack[kMaxDepth + 1];
  int top = 0;
  stack[top++] = 0;
  Real best2 = INFINITY;
  while (top > 0) {
    const Node& node = nodes_[stack[--top]];
    const Vec3 d = node.centre - q;
    const Real gap = std::sqrt(dot(d, d)) - node.radius;
    if (gap > 0 && gap * gap >= best2) continue;  // no triangle of this node can be closer
    if (node.left < 0) {
      for (int k = node.first; k < node.first + node.count; ++k) {
        const auto& f = faces_[order_[k]];
        best2 = std::min(best2, point_triangle_distance2(q, vertices_[f[0]], vertices_[f[1]], vertices_[f[2]]));
      }
    } else {  // nearer child last, so it is searched first and prunes the other
      const Vec3 l = nodes_[node.left].centre - q, r = nodes_[node.right].centre - q;
      const bool left_nearer = dot(l, l) < dot(r, r);
      stack[top++] = left_nearer ? node.right : node.left;
      stack[top++] = left_nearer ? node.left : node.right;
    }
  }
  return std::sqrt(best2);
}

void WindingTree::distances(const Real* points, size_t n, Real* out) const {
#pragma omp parallel for schedule(dynamic, 256)
  for (long i = 0; i < long(n); ++i) out[i] = distance({points[3 * i], points[3 * i + 1], points[3 * i + 2]});
}

}  // namespace rheompm
