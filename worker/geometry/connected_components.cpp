#include "worker/geometry/connected_components.h"

#include <numeric>
#include <utility>

namespace meshattn::geometry {

DisjointSets::DisjointSets(int64_t n) : parent_(n), size_(n, 1) {
  std::iota(parent_.begin(), parent_.end(), int64_t{0});
}

int64_t DisjointSets::find(int64_t x) {
  while (parent_[x] != x) {
    parent_[x] = parent_[parent_[x]];
    x = parent_[x];
  }
  return x;
}

void DisjointSets::unite(int64_t a, int64_t b) {
  a = find(a);
  b = find(b);
  if (a == b) return;
  if (size_[a] < size_[b]) std::swap(a, b);
  parent_[b] = a;
  size_[a] += size_[b];
}

VertexComponents vertexComponents(const Faces& F, int64_t num_vertices) {
  DisjointSets sets(num_vertices);
  for (int64_t f = 0; f < F.rows(); ++f) {
    sets.unite(F(f, 0), F(f, 1));
    sets.unite(F(f, 0), F(f, 2));
  }
  VertexComponents out;
  out.label.assign(num_vertices, -1);
  std::vector<int32_t> root_label(num_vertices, -1);
  for (int64_t v = 0; v < num_vertices; ++v) {
    const int64_t r = sets.find(v);
    if (root_label[r] < 0) root_label[r] = out.count++;
    out.label[v] = root_label[r];
  }
  return out;
}

}  // namespace meshattn::geometry
