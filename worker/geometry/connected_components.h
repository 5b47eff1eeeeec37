// Connected components of a triangle mesh's vertices (through shared faces).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "worker/geometry/surface_mesh.h"

namespace meshattn::geometry {

struct VertexComponents {
  std::vector<int32_t> label;  // #V: component of each vertex, 0..count-1 (an unreferenced vertex is its own)
  int32_t count = 0;
};

// F: #F x 3 int32 with indices in [0, num_vertices).
VertexComponents vertexComponents(const Faces& F, int64_t num_vertices);

// Union-find with path halving and union by size; used by validation and by the components.
class DisjointSets {
 public:
  explicit DisjointSets(int64_t n);
  int64_t find(int64_t x);
  void unite(int64_t a, int64_t b);

 private:
  std::vector<int64_t> parent_;
  std::vector<int64_t> size_;
};

}  // namespace meshattn::geometry
