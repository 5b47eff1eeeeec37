#include "tests/test_meshes.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <random>

#include "worker/geometry/icosphere.h"
#include "worker/geometry/mesh_io.h"

namespace meshattn::testing {

std::string testDataPath(const std::string& file) { return std::string(MESHATTN_TEST_DATA_DIR) + "/" + file; }
std::string externalDataPath(const std::string& relative) {
  return std::string(MESHATTN_EXTERNAL_DATA_DIR) + "/" + relative;
}

const std::vector<NamedMesh>& testMeshes() {
  static const std::vector<NamedMesh> meshes = [] {
    std::vector<NamedMesh> out;
    for (const auto& [file, closed] : std::vector<std::pair<std::string, bool>>{{"torus.obj", true},
                                                                                {"disk.off", false},
                                                                                {"two_octahedra.ply", true},
                                                                                {"tetrahedron.stl", true},
                                                                                {"two_tetrahedra.glb", true}}) {
      absl::StatusOr<geometry::LoadedMesh> loaded = geometry::readMesh(testDataPath(file));
      if (!loaded.ok()) {
        ADD_FAILURE() << "cannot load test mesh " << file << ": " << loaded.status();
        continue;
      }
      out.push_back({file, std::move(loaded->mesh), closed});
    }
    out.push_back({"icosphere2", geometry::icosphere(2), true});
    return out;
  }();
  return meshes;
}

geometry::SurfaceMesh uvSphere(int rings, int segments) {
  geometry::SurfaceMesh m;
  const int nv = 2 + (rings - 1) * segments;
  m.V.resize(nv, 3);
  m.V.row(0) << 0, 0, 1;
  for (int r = 1; r < rings; ++r) {
    const double theta = M_PI * r / rings;
    for (int s = 0; s < segments; ++s) {
      const double phi = 2 * M_PI * s / segments;
      m.V.row(1 + (r - 1) * segments + s) << std::sin(theta) * std::cos(phi), std::sin(theta) * std::sin(phi),
          std::cos(theta);
    }
  }
  m.V.row(nv - 1) << 0, 0, -1;
  std::vector<Eigen::Vector3i> faces;
  auto ring = [&](int r, int s) { return 1 + (r - 1) * segments + (s % segments); };
  for (int s = 0; s < segments; ++s) faces.emplace_back(0, ring(1, s), ring(1, s + 1));
  for (int r = 1; r < rings - 1; ++r) {
    for (int s = 0; s < segments; ++s) {
      faces.emplace_back(ring(r, s), ring(r + 1, s), ring(r + 1, s + 1));
      faces.emplace_back(ring(r, s), ring(r + 1, s + 1), ring(r, s + 1));
    }
  }
  for (int s = 0; s < segments; ++s) faces.emplace_back(nv - 1, ring(rings - 1, s + 1), ring(rings - 1, s));
  m.F.resize(static_cast<Eigen::Index>(faces.size()), 3);
  for (size_t f = 0; f < faces.size(); ++f) m.F.row(f) = faces[f].transpose();
  return m;
}

geometry::OperatorSet basicOperators(const geometry::SurfaceMesh& mesh) {
  geometry::OperatorOptions o;
  o.vertex_operators = false;
  o.eigen.k = 0;
  return geometry::computeOperators(mesh, o);
}

geometry::Vertices rigidMotion(const geometry::Vertices& V, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> n;
  const Eigen::Quaterniond q = Eigen::Quaterniond(n(rng), n(rng), n(rng), n(rng)).normalized();
  const Eigen::RowVector3d t(n(rng), n(rng), n(rng));
  geometry::Vertices out = V * q.toRotationMatrix().transpose();
  out.rowwise() += t;
  return out;
}

}  // namespace meshattn::testing
