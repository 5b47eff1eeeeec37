#include "worker/geometry/mesh_io.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "tests/test_meshes.h"
#include "worker/geometry/icosphere.h"

namespace meshattn::geometry {
namespace {

using ::testing::HasSubstr;

std::string tempPath(const std::string& name) {
  return (std::filesystem::temp_directory_path() / ("meshattn_io_" + std::to_string(::getpid()) + "_" + name)).string();
}

void expectSameMesh(const SurfaceMesh& a, const SurfaceMesh& b, double tol) {
  ASSERT_EQ(a.numVertices(), b.numVertices());
  ASSERT_EQ(a.numFaces(), b.numFaces());
  EXPECT_LE((a.V - b.V).cwiseAbs().maxCoeff(), tol);
  EXPECT_EQ(a.F, b.F);
}

TEST(MeshIo, CommittedMeshesLoadWithExpectedCounts) {
  const auto& meshes = testing::testMeshes();
  ASSERT_EQ(meshes.size(), 6u);
  EXPECT_EQ(meshes[0].mesh.numVertices(), 288);  // torus.obj
  EXPECT_EQ(meshes[0].mesh.numFaces(), 576);
  EXPECT_EQ(meshes[1].mesh.numVertices(), 121);  // disk.off: 20 triangles + 100 quads
  EXPECT_EQ(meshes[1].mesh.numFaces(), 220);
  EXPECT_EQ(meshes[2].mesh.numVertices(), 12);  // two_octahedra.ply
  EXPECT_EQ(meshes[3].mesh.numVertices(), 4);   // tetrahedron.stl, welded from 12 corners
  EXPECT_EQ(meshes[3].mesh.numFaces(), 4);
  EXPECT_EQ(meshes[4].mesh.numVertices(), 8);  // two_tetrahedra.glb: one mesh, two nodes
  EXPECT_EQ(meshes[4].mesh.numFaces(), 8);
}

// Every upload keeps the map of its faces: a polygon's fan shares its face, a face that welding
// collapses maps to no triangle, and the first triangle of each face is where its fan starts.
TEST(MeshIo, FaceMapsFollowPolygonsAndCollapsedFaces) {
  MeshReadOptions o;
  o.format = MeshFormat::kObj;
  o.weld = true;
  absl::StatusOr<LoadedMesh> m =
      readMeshFromBytes("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 1 0 0\nv 2 0 0\nf 1 2 3 4\nf 2 5 3\nf 2 6 3\n", o);
  ASSERT_TRUE(m.ok()) << m.status();
  EXPECT_EQ(m->mesh.numFaces(), 3);  // the quad's two triangles and the last face; face 1 collapsed
  EXPECT_EQ(m->triangle_face, (std::vector<int64_t>{0, 0, 2}));
  EXPECT_EQ(m->face_map, (std::vector<int64_t>{0, -1, 2}));
  EXPECT_EQ(m->vertex_map[4], m->vertex_map[1]);
}

TEST(MeshIo, PolygonsAreFanTriangulated) {
  absl::StatusOr<LoadedMesh> disk = readMesh(testing::testDataPath("disk.off"));
  ASSERT_TRUE(disk.ok()) << disk.status();
  EXPECT_EQ(disk->polygons_triangulated, 100);
}

TEST(MeshIo, StlIsAlwaysWelded) {
  absl::StatusOr<LoadedMesh> tet = readMesh(testing::testDataPath("tetrahedron.stl"));
  ASSERT_TRUE(tet.ok()) << tet.status();
  EXPECT_EQ(tet->mesh.numVertices(), 4);
}

class RoundTrip : public ::testing::TestWithParam<std::string> {};

TEST_P(RoundTrip, WriteThenReadGivesTheSameMesh) {
  const SurfaceMesh sphere = icosphere(2);
  const std::string path = tempPath("roundtrip." + GetParam().substr(0, 3));
  MeshWriteOptions write;
  write.ply_encoding = GetParam() == "ply-ascii" ? PlyEncoding::kAscii : PlyEncoding::kBinaryLittleEndian;
  ASSERT_TRUE(writeMesh(path, sphere, write).ok());
  absl::StatusOr<LoadedMesh> back = readMesh(path);
  ASSERT_TRUE(back.ok()) << back.status();
  // Coordinates are written with 17 significant digits or in binary and parsed as doubles: exact.
  expectSameMesh(sphere, back->mesh, 0.0);
  std::filesystem::remove(path);
}

INSTANTIATE_TEST_SUITE_P(Formats, RoundTrip, ::testing::Values("obj", "ply-ascii", "ply-binary"));

TEST(MeshIo, OffAndCoffAndBinaryStlFromBytes) {
  const std::string off = "OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n1 1 0\n3 0 1 2\n3 1 3 2\n";
  MeshReadOptions o;
  o.format = MeshFormat::kOff;
  absl::StatusOr<LoadedMesh> a = readMeshFromBytes(off, o);
  ASSERT_TRUE(a.ok()) << a.status();
  EXPECT_EQ(a->mesh.numFaces(), 2);

  const std::string coff = "COFF\n3 1 0\n0 0 0 255 0 0 255\n1 0 0 0 255 0 255\n0 1 0 0 0 255 255\n3 0 1 2\n";
  absl::StatusOr<LoadedMesh> c = readMeshFromBytes(coff, o);
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(c->mesh.numVertices(), 3);
  EXPECT_DOUBLE_EQ(c->mesh.V(1, 0), 1.0);

  // Binary STL: 80-byte header, count, then 50 bytes per triangle.
  std::string stl(80, ' ');
  const uint32_t count = 2;
  stl.append(reinterpret_cast<const char*>(&count), 4);
  const float tris[2][12] = {{0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1, 0}, {0, 0, 1, 1, 0, 0, 1, 1, 0, 0, 1, 0}};
  for (const auto& t : tris) {
    stl.append(reinterpret_cast<const char*>(t), sizeof t);
    stl.append(2, '\0');
  }
  MeshReadOptions s;
  s.format = MeshFormat::kStl;
  absl::StatusOr<LoadedMesh> b = readMeshFromBytes(stl, s);
  ASSERT_TRUE(b.ok()) << b.status();
  EXPECT_EQ(b->mesh.numFaces(), 2);
  EXPECT_EQ(b->mesh.numVertices(), 4);  // 6 corners welded to 4
}

TEST(MeshIo, PlyWithScalarsAndColorsIsReadable) {
  const SurfaceMesh sphere = icosphere(1);
  MeshWriteOptions w;
  w.format = MeshFormat::kPly;
  w.scalar_names = {"hks0"};
  w.scalars = {sphere.V.col(2)};
  w.colors = Eigen::MatrixX3d::Constant(sphere.numVertices(), 3, 0.5);
  absl::StatusOr<std::string> bytes = writeMeshToString(sphere, w);
  ASSERT_TRUE(bytes.ok()) << bytes.status();
  EXPECT_THAT(*bytes, HasSubstr("property float hks0"));
  EXPECT_THAT(*bytes, HasSubstr("property uchar red"));
  MeshReadOptions r;
  r.format = MeshFormat::kPly;
  absl::StatusOr<LoadedMesh> back = readMeshFromBytes(*bytes, r);
  ASSERT_TRUE(back.ok()) << back.status();
  expectSameMesh(sphere, back->mesh, 1e-6);
}

TEST(MeshIo, WriterRefusesMismatchedChannels) {
  const SurfaceMesh sphere = icosphere(0);
  MeshWriteOptions w;
  w.format = MeshFormat::kPly;
  w.scalar_names = {"x"};
  w.scalars = {Eigen::VectorXd::Zero(3)};
  absl::StatusOr<std::string> bytes = writeMeshToString(sphere, w);
  EXPECT_EQ(bytes.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(bytes.status().message()), HasSubstr("has 3 values for 12 vertices"));
  w.format = MeshFormat::kObj;
  w.scalar_names.clear();
  w.scalars.clear();
  w.colors = Eigen::MatrixX3d::Zero(12, 3);
  EXPECT_EQ(writeMeshToString(sphere, w).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(MeshIo, OutOfRangeIndexNamesFaceAndVertex) {
  MeshReadOptions o;
  o.format = MeshFormat::kOff;
  const std::string off = "OFF\n3 2 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n3 0 1 7\n";
  absl::StatusOr<LoadedMesh> m = readMeshFromBytes(off, o);
  ASSERT_FALSE(m.ok());
  EXPECT_EQ(m.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(m.status().message(), "OFF data: face 1 references vertex 7 but the mesh has 3 vertices");

  absl::StatusOr<LoadedMesh> raw = meshFromArrays({0, 0, 0, 1, 0, 0, 0, 1, 0}, {0, 1, 2, 0, 1, 99999});
  ASSERT_FALSE(raw.ok());
  EXPECT_EQ(raw.status().message(), "face 1 references vertex 99999 but the mesh has 3 vertices");
}

TEST(MeshIo, BadInputGivesClearErrors) {
  MeshReadOptions o;
  o.format = MeshFormat::kPly;
  EXPECT_EQ(readMeshFromBytes("", o).status().code(), absl::StatusCode::kInvalidArgument);
  absl::StatusOr<LoadedMesh> garbage = readMeshFromBytes("this is not a ply file", o);
  EXPECT_EQ(garbage.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(garbage.status().message()), HasSubstr("not a valid PLY file"));
  o.format = MeshFormat::kObj;
  absl::StatusOr<LoadedMesh> no_faces = readMeshFromBytes("v 0 0 0\nv 1 0 0\n", o);
  EXPECT_THAT(std::string(no_faces.status().message()), HasSubstr("no faces"));
  EXPECT_EQ(readMesh("/nonexistent/mesh.obj").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(readMesh("mesh.xyz").status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(parseMeshFormat("fbx").status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(meshFromArrays({0, 0}, {}).status().message(), "positions has 2 values, not a multiple of 3");
}

TEST(MeshIo, ObjVertexLinesThatDoNotParseAreRefusedNotSkipped) {
  // Skipping "v nan ..." silently would shift every later index by one.
  MeshReadOptions o;
  o.format = MeshFormat::kObj;
  const std::string obj = "v 0 0 0\nv nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 3 4\n";
  absl::StatusOr<LoadedMesh> m = readMeshFromBytes(obj, o);
  EXPECT_EQ(m.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(m.status().message()), HasSubstr("line 2 \"v nan 0 0\""));
  absl::StatusOr<LoadedMesh> missing = readMeshFromBytes("v 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 2 3 4\n", o);
  EXPECT_EQ(missing.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(missing.status().message()), HasSubstr("line 1"));
  // Vertex normals and texture coordinates ("vn", "vt") are not vertex lines.
  absl::StatusOr<LoadedMesh> ok = readMeshFromBytes("v 0 0 0\nvn 0 0 1\nvt 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", o);
  ASSERT_TRUE(ok.ok()) << ok.status();
  EXPECT_EQ(ok->mesh.numVertices(), 3);
}

TEST(MeshIo, LimitsAreEnforced) {
  MeshReadOptions o;
  o.format = MeshFormat::kObj;
  o.limits.max_bytes = 10;
  EXPECT_EQ(readMeshFromBytes("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", o).status().code(),
            absl::StatusCode::kResourceExhausted);
  o.limits = MeshLimits{};
  o.limits.max_vertices = 2;
  absl::StatusOr<LoadedMesh> m = readMeshFromBytes("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", o);
  EXPECT_EQ(m.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(m.status().message()), HasSubstr("exceeds the limits"));
}

TEST(MeshIo, WeldAndUnreferencedKeepIndexMaps) {
  // Two triangles sharing an edge but stored with separate corners, plus an unused vertex.
  const std::vector<double> P = {0, 0, 0, 1, 0, 0, 0, 1, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0, 5, 5, 5};
  const std::vector<int64_t> T = {0, 1, 2, 3, 4, 5};
  MeshReadOptions o;
  o.weld = true;
  absl::StatusOr<LoadedMesh> m = meshFromArrays(P, T, o);
  ASSERT_TRUE(m.ok()) << m.status();
  EXPECT_EQ(m->mesh.numVertices(), 4);
  EXPECT_EQ(m->vertices_welded, 2);
  EXPECT_EQ(m->vertices_unreferenced, 1);
  EXPECT_EQ(m->vertex_map[6], -1);
  EXPECT_EQ(m->vertex_map[3], m->vertex_map[1]);
  for (int64_t v = 0; v < m->mesh.numVertices(); ++v) {
    EXPECT_EQ(m->vertex_map[m->source_vertex[v]], v);
    EXPECT_EQ(m->mesh.V.row(v), Eigen::Map<const Eigen::RowVector3d>(&P[3 * m->source_vertex[v]]));
  }
  // Without welding nothing merges; without dropping, the unused vertex stays.
  o.weld = false;
  o.drop_unreferenced = false;
  absl::StatusOr<LoadedMesh> raw = meshFromArrays(P, T, o);
  ASSERT_TRUE(raw.ok());
  EXPECT_EQ(raw->mesh.numVertices(), 7);
}

TEST(MeshIo, WeldToleranceMergesNearbyVertices) {
  const std::vector<double> P = {0, 0, 0, 1, 0, 0, 0, 1, 0, 1 + 1e-9, 0, 0, 1, 1, 0, 0, 1 + 1e-9, 0};
  MeshReadOptions o;
  o.weld = true;
  o.weld_tolerance = 1e-6;
  absl::StatusOr<LoadedMesh> m = meshFromArrays(P, {0, 1, 2, 3, 4, 5}, o);
  ASSERT_TRUE(m.ok());
  EXPECT_EQ(m->mesh.numVertices(), 4);
  o.weld_tolerance = 0;
  EXPECT_EQ(meshFromArrays(P, {0, 1, 2, 3, 4, 5}, o)->mesh.numVertices(), 6);
}

}  // namespace
}  // namespace meshattn::geometry
