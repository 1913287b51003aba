// Python access to the geometry of body seeding (rheompm._core.geometry): the fast generalized winding
// number that rheompm/mesh.py uses to fill triangle meshes with particles, and the nearest-triangle
// distance of mesh colliders.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include <array>
#include <vector>

#include "winding_tree.hpp"

namespace nb = nanobind;
using namespace rheompm;

namespace {

using Points = nb::ndarray<const double, nb::shape<-1, 3>, nb::c_contig, nb::device::cpu>;
using Faces = nb::ndarray<const int64_t, nb::shape<-1, 3>, nb::c_contig, nb::device::cpu>;
using Values = nb::ndarray<nb::numpy, Real, nb::ndim<1>>;

std::vector<Real> to_real(const Points& a) { return std::vector<Real>(a.data(), a.data() + a.size()); }

// Builds the tree of the mesh and evaluates query(tree, points, n, out) over the points, GIL released.
template <class Query>
Values per_point(const Points& vertices, const Faces& faces, const Points& points, Query&& query) {
  std::vector<Vec3> v(vertices.shape(0));
  for (size_t i = 0; i < v.size(); ++i)
    v[i] = {Real(vertices(i, 0)), Real(vertices(i, 1)), Real(vertices(i, 2))};
  std::vector<std::array<int, 3>> f(faces.shape(0));
  for (size_t i = 0; i < f.size(); ++i) f[i] = {int(faces(i, 0)), int(faces(i, 1)), int(faces(i, 2))};
  const std::vector<Real> q = to_real(points);
  auto* out = new std::vector<Real>(points.shape(0));
  nb::capsule owner(out, [](void* p) noexcept { delete static_cast<std::vector<Real>*>(p); });
  {
    const WindingTree tree(std::move(v), std::move(f));
    nb::gil_scoped_release unlocked;
    query(tree, q.data(), out->size(), out->data());
  }
  const size_t shape[1] = {out->size()};
  return Values(out->data(), 1, shape, owner);
}

Values winding_numbers(const Points& vertices, const Faces& faces, const Points& points, double beta) {
  return per_point(vertices, faces, points, [beta](const WindingTree& t, const Real* q, size_t n, Real* out) {
    t.winding_numbers(q, n, Real(beta), out);
  });
}

Values distances(const Points& vertices, const Faces& faces, const Points& points) {
  return per_point(vertices, faces, points,
                   [](const WindingTree& t, const Real* q, size_t n, Real* out) { t.distances(q, n, out); });
}

}  // namespace

void bind_geometry(nb::module_& root) {
  nb::module_ m = root.def_submodule("geometry", "geometry of body seeding");
  m.def("winding_numbers", &winding_numbers, nb::arg("vertices"), nb::arg("faces"), nb::arg("points"),
        nb::arg("beta"),
        "Generalized winding number of the triangle mesh (vertices (V, 3), faces (F, 3) int64) at points "
        "(N, 3): 1 inside a closed outward-oriented mesh, 0 outside. Tree nodes farther than beta times "
        "their radius count by a second-order far-field expansion (Barill et al. 2018); beta = inf is exact.");
  m.def("distances", &distances, nb::arg("vertices"), nb::arg("faces"), nb::arg("points"),
        "Unsigned distance from each point (N, 3) to the nearest triangle of the mesh.");
}
