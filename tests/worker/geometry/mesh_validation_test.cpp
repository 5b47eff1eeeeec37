#include "worker/geometry/mesh_validation.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "tests/test_meshes.h"
#include "worker/geometry/icosphere.h"

namespace meshattn::geometry {
namespace {

using ::testing::HasSubstr;

SurfaceMesh make(std::vector<Eigen::RowVector3d> V, std::vector<Eigen::RowVector3i> F) {
  SurfaceMesh m;
  m.V.resize(static_cast<Eigen::Index>(V.size()), 3);
  for (size_t i = 0; i < V.size(); ++i) m.V.row(i) = V[i];
  m.F.resize(static_cast<Eigen::Index>(F.size()), 3);
  for (size_t i = 0; i < F.size(); ++i) m.F.row(i) = F[i];
  return m;
}

TEST(MeshValidation, TopologyOfCommittedMeshes) {
  for (const auto& [name, mesh, closed] : testing::testMeshes()) {
    SCOPED_TRACE(name);
    const ValidationReport r = validateMesh(mesh);
    EXPECT_TRUE(r.isUsable());
    EXPECT_TRUE(r.isManifold());
    EXPECT_TRUE(r.isOriented());
    EXPECT_EQ(r.isClosed(), closed);
    EXPECT_EQ(r.unreferenced_vertices, 0);
  }
  const auto& m = testing::testMeshes();
  EXPECT_EQ(validateMesh(m[0].mesh).genus, 1);           // torus
  EXPECT_EQ(validateMesh(m[1].mesh).boundary_loops, 1);  // disk
  EXPECT_EQ(validateMesh(m[1].mesh).genus, 0);
  EXPECT_EQ(validateMesh(m[2].mesh).connected_components, 2);  // two octahedra
  EXPECT_EQ(validateMesh(m[2].mesh).genus, 0);
  EXPECT_EQ(validateMesh(m[4].mesh).connected_components, 2);  // two tetrahedra (glTF instances)
  EXPECT_EQ(validateMesh(m[4].mesh).euler_characteristic, 4);
  EXPECT_EQ(validateMesh(m[5].mesh).euler_characteristic, 2);  // icosphere
}

TEST(MeshValidation, AreaAndBoundingBoxOfSphere) {
  const ValidationReport r = validateMesh(icosphere(4));
  EXPECT_NEAR(r.total_area, 4 * M_PI, 0.01 * 4 * M_PI);
  EXPECT_LT(r.total_area, 4 * M_PI);  // inscribed polyhedron
  EXPECT_NEAR(r.bounding_box.max.x(), 1.0, 1e-12);
  EXPECT_NEAR(r.bounding_box.min.z(), -1.0, 1e-12);
  EXPECT_EQ(r.num_edges, 3 * r.num_faces / 2);
}

TEST(MeshValidation, NonFiniteCoordinates) {
  SurfaceMesh m = icosphere(1);
  m.V(7, 1) = std::numeric_limits<double>::quiet_NaN();
  const ValidationReport r = validateMesh(m);
  EXPECT_EQ(r.non_finite_vertices, 1);
  EXPECT_EQ(r.non_finite_vertex_list, std::vector<int64_t>{7});
  EXPECT_FALSE(r.isUsable());
  EXPECT_EQ(checkForOperators(r, OperatorMode::kRobust).message(),
            "vertex 7 has a non-finite coordinate (1 such vertices)");
}

TEST(MeshValidation, OutOfRangeIndexIsNamed) {
  SurfaceMesh m = icosphere(1);
  m.F(30, 2) = 99999;
  const ValidationReport r = validateMesh(m);
  EXPECT_EQ(r.out_of_range_faces, 1);
  EXPECT_EQ(r.first_out_of_range, "face 30 references vertex 99999 but the mesh has 42 vertices");
  EXPECT_THAT(std::string(checkForOperators(r, OperatorMode::kRobust).message()),
              HasSubstr("face 30 references vertex 99999"));
}

TEST(MeshValidation, RepeatedIndexAndZeroAreaAndNeedle) {
  // 0-1-2 good; 0-1-3 zero area (3 on the segment 0-1); 0-2-2 repeated; 1-4-2 needle.
  const SurfaceMesh m =
      make({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0.5, 0, 0}, {1, 1e-5, 0}}, {{0, 1, 2}, {0, 1, 3}, {0, 2, 2}, {1, 4, 2}});
  const ValidationReport r = validateMesh(m);
  EXPECT_EQ(r.repeated_index_faces, 1);
  EXPECT_EQ(r.repeated_index_face_list, std::vector<int64_t>{2});
  EXPECT_EQ(r.zero_area_faces, 1);
  EXPECT_EQ(r.zero_area_face_list, std::vector<int64_t>{1});
  EXPECT_EQ(r.needle_faces, 1);
  EXPECT_EQ(r.needle_face_list, std::vector<int64_t>{3});
  EXPECT_THAT(std::string(checkForOperators(r, OperatorMode::kStrict).message()), HasSubstr("face 2 repeats"));
  ValidationReport no_repeat = r;
  no_repeat.repeated_index_faces = 0;
  EXPECT_EQ(checkForOperators(no_repeat, OperatorMode::kStrict).message(),
            "face 1 has zero area (1 such faces); robust mode mollifies them");
  EXPECT_TRUE(checkForOperators(r, OperatorMode::kRobust).ok());
}

TEST(MeshValidation, NonManifoldEdgeAndVertex) {
  // Three triangles on edge 0-1 (a "book"), and a bow-tie at vertex 5.
  const SurfaceMesh book =
      make({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}}, {{0, 1, 2}, {1, 0, 3}, {0, 1, 4}});
  ValidationReport r = validateMesh(book);
  EXPECT_EQ(r.non_manifold_edges, 1);
  ASSERT_EQ(r.non_manifold_edge_list.size(), 1u);
  EXPECT_EQ(r.non_manifold_edge_list[0], std::make_pair(0, 1));
  EXPECT_FALSE(r.isManifold());
  EXPECT_EQ(r.genus, -1);

  const SurfaceMesh bowtie =
      make({{-1, -1, 0}, {-1, 1, 0}, {1, -1, 0}, {1, 1, 0}, {0, 2, 0}, {0, 0, 0}}, {{0, 5, 1}, {2, 3, 5}});
  r = validateMesh(bowtie);
  EXPECT_EQ(r.non_manifold_edges, 0);
  EXPECT_EQ(r.non_manifold_vertices, 1);
  EXPECT_EQ(r.non_manifold_vertex_list, std::vector<int64_t>{5});
  EXPECT_EQ(r.unreferenced_vertices, 1);  // vertex 4
}

TEST(MeshValidation, InconsistentOrientationAndDuplicates) {
  SurfaceMesh m = icosphere(1);
  std::swap(m.F(5, 0), m.F(5, 1));
  ValidationReport r = validateMesh(m);
  EXPECT_EQ(r.inconsistently_oriented_edges, 3);
  EXPECT_FALSE(r.isOriented());
  EXPECT_EQ(r.genus, -1);

  SurfaceMesh d = icosphere(0);
  d.F.conservativeResize(d.F.rows() + 1, 3);
  d.F.row(d.F.rows() - 1) = d.F.row(0);
  r = validateMesh(d);
  EXPECT_EQ(r.duplicate_faces, 1);
  EXPECT_EQ(r.non_manifold_edges, 3);
}

TEST(MeshValidation, SummaryNamesEachFinding) {
  const SurfaceMesh m = make({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}}, {{0, 1, 2}});
  const std::string s = validateMesh(m).summary();
  EXPECT_THAT(s, HasSubstr("3 vertices, 1 faces"));
  EXPECT_THAT(s, HasSubstr("3 boundary edges in 1 loop(s)"));
}

TEST(MeshValidation, EmptyMeshIsRefused) {
  EXPECT_EQ(checkForOperators(validateMesh(SurfaceMesh{}), OperatorMode::kRobust).message(),
            "the mesh has no vertices");
}

}  // namespace
}  // namespace meshattn::geometry
