// Fast generalized winding number (and nearest-triangle distance) of a triangle mesh (Barill et al. 2018, to second order): a bounding-volume
// tree over the triangles; a node far from the query point (distance > beta * its radius) contributes its
// Taylor expansion, a near one its children or, at a leaf, the exact solid angles of its triangles.
#pragma once
#include <array>
#include <vector>

#include "rheompm/mat3.hpp"

namespace rheompm {

class WindingTree {
 public:
  // Throws std::invalid_argument for a face index outside the vertex list.
  WindingTree(std::vector<Vec3> vertices, std::vector<std::array<int, 3>> faces);

  // w(q); beta = infinity evaluates every triangle exactly.
  Real winding_number(Vec3 q, Real beta) const;
  // w at n points (x, y, z interleaved), in parallel over the points.
  void winding_numbers(const Real* points, size_t n, Real beta, Real* out) const;
  // Distance from q to the nearest triangle (branch and bound: a node's triangles lie within its radius).
  Real distance(Vec3 q) const;
  void distances(const Real* points, size_t n, Real* out) const;

 private:
  struct Node {
    Vec3 centre;       // area-weighted centroid of the node's triangles
    Vec3 area_normal;  // sum of area-weighted normals (the dipole)
    Mat3 moment;       // sum of area-weighted normal (x) (centroid - centre): the next Taylor term
    Real radius;       // largest distance from centre to a vertex of the node
    int first, count;  // triangles order_[first, first + count)
    int left, right;   // children, -1 at a leaf
  };
  int build(int first, int count, int level);

  std::vector<Vec3> vertices_;
  std::vector<std::array<int, 3>> faces_;
  std::vector<int> order_;
  std::vector<Node> nodes_;
};

}  // namespace rheompm
