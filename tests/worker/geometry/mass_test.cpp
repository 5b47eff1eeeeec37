#include "worker/geometry/mass.h"

#include <gtest/gtest.h>

#include "tests/test_meshes.h"
#include "worker/geometry/mesh_validation.h"

namespace meshattn::geometry {
namespace {

TEST(Mass, SumsToTheAreaForBothTypes) {
  for (const auto& [name, mesh, closed] : testing::testMeshes()) {
    SCOPED_TRACE(name);
    const EdgeLengths l = faceEdgeLengths(mesh.V, mesh.F);
    const Eigen::VectorXd A = faceAreas(l);
    const double area = validateMesh(mesh).total_area;
    for (MassType type : {MassType::kBarycentric, MassType::kMixedVoronoi}) {
      const Eigen::VectorXd M = lumpedMass(mesh.F, l, A, mesh.numVertices(), type);
      EXPECT_NEAR(M.sum(), area, 1e-12 * area);
      EXPECT_GT(M.minCoeff(), 0.0);
    }
  }
}

TEST(Mass, VoronoiOfEquilateralAndObtuseTriangles) {
  // Equilateral: Voronoi areas equal the barycentric thirds.
  Vertices V(3, 3);
  V << 0, 0, 0, 1, 0, 0, 0.5, std::sqrt(3.0) / 2, 0;
  Faces F(1, 3);
  F << 0, 1, 2;
  EdgeLengths l = faceEdgeLengths(V, F);
  Eigen::VectorXd A = faceAreas(l);
  Eigen::VectorXd M = lumpedMass(F, l, A, 3, MassType::kMixedVoronoi);
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(M[i], A[0] / 3, 1e-15);
  // Obtuse at vertex 2: it gets half, the others a quarter each.
  V << 0, 0, 0, 1, 0, 0, 0.5, 0.1, 0;
  l = faceEdgeLengths(V, F);
  A = faceAreas(l);
  M = lumpedMass(F, l, A, 3, MassType::kMixedVoronoi);
  EXPECT_NEAR(M[2], A[0] / 2, 1e-15);
  EXPECT_NEAR(M[0], A[0] / 4, 1e-15);
  // Right triangle (not obtuse): the right-angle corner gets (a^2 + b^2)/8 cot 45 = 1/4 of A*2.
  V << 0, 0, 0, 1, 0, 0, 0, 1, 0;
  l = faceEdgeLengths(V, F);
  A = faceAreas(l);
  M = lumpedMass(F, l, A, 3, MassType::kMixedVoronoi);
  EXPECT_NEAR(M[0], 0.25, 1e-15);
  EXPECT_NEAR(M[1], 0.125, 1e-15);
}

TEST(Mass, UnreferencedVertexHasZeroMass) {
  Vertices V(4, 3);
  V << 0, 0, 0, 1, 0, 0, 0, 1, 0, 5, 5, 5;
  Faces F(1, 3);
  F << 0, 1, 2;
  const EdgeLengths l = faceEdgeLengths(V, F);
  EXPECT_EQ(lumpedMass(F, l, faceAreas(l), 4)[3], 0.0);
}

}  // namespace
}  // namespace meshattn::geometry
