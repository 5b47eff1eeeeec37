#include "train/skinning_weights.h"

#include <limits>

#include "worker/geometry/mesh_io.h"

namespace meshattn::train {

Eigen::SparseMatrix<double, Eigen::RowMajor> normalizedWeights(
    const geometry::Vertices& V, const std::vector<std::vector<std::pair<int, double>>>& influences,
    const std::vector<Joint>& joints) {
  std::vector<Eigen::Triplet<double>> t;
  for (size_t i = 0; i < influences.size(); ++i) {
    double sum = 0;
    for (const auto& [q, w] : influences[i]) sum += w;
    if (sum > 0) {
      for (const auto& [q, w] : influences[i]) t.emplace_back(int(i), q, w / sum);
      continue;
    }
    int nearest = 0;
    double best = std::numeric_limits<double>::infinity();
    for (size_t q = 0; q < joints.size(); ++q) {
      const double d = (joints[q].bind_global.block<3, 1>(0, 3).transpose() - V.row(Eigen::Index(i))).squaredNorm();
      if (d < best) best = d, nearest = int(q);
    }
    t.emplace_back(int(i), nearest, 1.0);
  }
  Eigen::SparseMatrix<double, Eigen::RowMajor> W(Eigen::Index(influences.size()), Eigen::Index(joints.size()));
  W.setFromTriplets(t.begin(), t.end());  // duplicates (same joint twice) are summed
  return W;
}

void setWeldedRest(SkinnedCharacter& c, const geometry::SurfaceMesh& soup,
                   const std::vector<std::vector<std::pair<int, double>>>& influences) {
  geometry::MeshReadOptions weld;
  weld.weld = true;
  const geometry::LoadedMesh welded = geometry::cleanMesh(soup, weld);
  c.rest = welded.mesh;
  std::vector<std::vector<std::pair<int, double>>> per_vertex;
  for (int64_t src : welded.source_vertex) per_vertex.push_back(influences[size_t(src)]);
  c.weights = normalizedWeights(c.rest.V, per_vertex, c.joints);
}

}  // namespace meshattn::train
