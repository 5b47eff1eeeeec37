// glTF / GLB uploads (worker/geometry/gltf_parser.cpp): node transforms, primitive modes, the
// committed scene, and hostile files (external URIs, out-of-bounds accessors, cycles, limits,
// every truncation).
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cstring>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "tests/test_meshes.h"
#include "worker/geometry/mesh_io.h"
#include "worker/geometry/mesh_parsers.h"

namespace meshattn::geometry {
namespace {

using nlohmann::json;

std::string fileBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

void appendFloats(std::string& out, const std::vector<float>& v) {
  out.append(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(float));
}

// One triangle (or what `indices` makes of three to five vertices), positions float32 and
// indices uint32, as a glTF document with its binary buffer.
struct Asset {
  json doc;
  std::string bin;
};

Asset triangleAsset(const std::vector<float>& positions, const std::vector<uint32_t>& indices, int mode = 4) {
  Asset a;
  appendFloats(a.bin, positions);
  const size_t index_offset = a.bin.size();
  a.bin.append(reinterpret_cast<const char*>(indices.data()), indices.size() * 4);
  a.doc = {{"asset", {{"version", "2.0"}}},
           {"scene", 0},
           {"scenes", {{{"nodes", {0}}}}},
           {"nodes", {{{"mesh", 0}}}},
           {"meshes", {{{"primitives", {{{"attributes", {{"POSITION", 0}}}, {"indices", 1}, {"mode", mode}}}}}}},
           {"accessors",
            {{{"bufferView", 0}, {"componentType", 5126}, {"count", positions.size() / 3}, {"type", "VEC3"}},
             {{"bufferView", 1}, {"componentType", 5125}, {"count", indices.size()}, {"type", "SCALAR"}}}},
           {"bufferViews",
            {{{"buffer", 0}, {"byteOffset", 0}, {"byteLength", index_offset}},
             {{"buffer", 0}, {"byteOffset", index_offset}, {"byteLength", indices.size() * 4}}}},
           {"buffers", {{{"byteLength", a.bin.size()}}}}};
  return a;
}

std::string glb(const Asset& a) {
  std::string text = a.doc.dump();
  text.append((4 - text.size() % 4) % 4, ' ');
  std::string bin = a.bin;
  bin.append((4 - bin.size() % 4) % 4, '\0');
  auto u32 = [](uint32_t v) { return std::string(reinterpret_cast<const char*>(&v), 4); };
  const std::string body =
      u32(uint32_t(text.size())) + "JSON" + text + u32(uint32_t(bin.size())) + std::string("BIN\0", 4) + bin;
  return "glTF" + u32(2) + u32(uint32_t(12 + body.size())) + body;
}

const std::vector<float> kTriangle = {0, 0, 0, 1, 0, 0, 0, 1, 0};

TEST(GltfParser, ReadsATrianglePrimitiveAsItIs) {
  absl::StatusOr<MeshSoup> soup = parseGltf(glb(triangleAsset(kTriangle, {0, 1, 2})), true, {});
  ASSERT_TRUE(soup.ok()) << soup.status();
  EXPECT_EQ(soup->positions, std::vector<double>(kTriangle.begin(), kTriangle.end()));
  EXPECT_EQ(soup->triangles, (std::vector<int64_t>{0, 1, 2}));
  EXPECT_EQ(soup->triangle_face, (std::vector<int64_t>{0}));
  EXPECT_EQ(soup->file_faces, 1);
}

TEST(GltfParser, AppliesNodeTransformsThroughTheHierarchy) {
  Asset a = triangleAsset(kTriangle, {0, 1, 2});
  // Parent: rotate 90 degrees about z, scale 2; child: translate (0, 0, 1) and hold the mesh.
  const double s = std::sqrt(0.5);
  a.doc["nodes"] = {{{"rotation", {0, 0, s, s}}, {"scale", {2, 2, 2}}, {"children", {1}}},
                    {{"mesh", 0}, {"translation", {0, 0, 1}}}};
  absl::StatusOr<MeshSoup> soup = parseGltf(glb(a), true, {});
  ASSERT_TRUE(soup.ok()) << soup.status();
  // world = R * S * T: (x, y, z) -> 2 * Rz90 (x, y, z + 1) = (-2y, 2x, 2z + 2).
  const std::vector<double> expected = {0, 0, 2, 0, 2, 2, -2, 0, 2};
  ASSERT_EQ(soup->positions.size(), expected.size());
  for (size_t k = 0; k < expected.size(); ++k) EXPECT_NEAR(soup->positions[k], expected[k], 1e-12) << k;
  EXPECT_EQ(soup->triangles, (std::vector<int64_t>{0, 1, 2}));
}

TEST(GltfParser, AColumnMajorMatrixIsTheNodesTransform) {
  Asset a = triangleAsset(kTriangle, {0, 1, 2});
  a.doc["nodes"][0]["matrix"] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 5, 6, 7, 1};  // translation (5, 6, 7)
  absl::StatusOr<MeshSoup> soup = parseGltf(glb(a), true, {});
  ASSERT_TRUE(soup.ok()) << soup.status();
  EXPECT_EQ(soup->positions, (std::vector<double>{5, 6, 7, 6, 6, 7, 5, 7, 7}));
}

TEST(GltfParser, AMirroringTransformKeepsTheOrientation) {
  Asset a = triangleAsset(kTriangle, {0, 1, 2});
  a.doc["nodes"][0]["scale"] = {-1, 1, 1};
  absl::StatusOr<MeshSoup> soup = parseGltf(glb(a), true, {});
  ASSERT_TRUE(soup.ok()) << soup.status();
  // The mirrored triangle is wound the other way, so its normal stays +z.
  EXPECT_EQ(soup->triangles, (std::vector<int64_t>{0, 2, 1}));
  const Eigen::Map<const Eigen::Matrix<double, 3, 3>> p(soup->positions.data());
  const Eigen::Vector3d n = (p.col(soup->triangles[1]) - p.col(0)).cross(p.col(soup->triangles[2]) - p.col(0));
  EXPECT_GT(n.z(), 0);
}

TEST(GltfParser, StripsAndFansBecomeTriangles) {
  const std::vector<float> quad = {0, 0, 0, 1, 0, 0, 0, 1, 0, 1, 1, 0};
  absl::StatusOr<MeshSoup> strip = parseGltf(glb(triangleAsset(quad, {0, 1, 2, 3}, 5)), true, {});
  ASSERT_TRUE(strip.ok()) << strip.status();
  EXPECT_EQ(strip->triangles, (std::vector<int64_t>{0, 1, 2, 2, 1, 3}));  // every other one flipped
  absl::StatusOr<MeshSoup> fan = parseGltf(glb(triangleAsset(quad, {0, 1, 3, 2}, 6)), true, {});
  ASSERT_TRUE(fan.ok()) << fan.status();
  EXPECT_EQ(fan->triangles, (std::vector<int64_t>{0, 1, 3, 0, 3, 2}));
  EXPECT_EQ(fan->triangle_face, (std::vector<int64_t>{0, 1}));
}

TEST(GltfParser, JsonWithADataUriEqualsTheGlb) {
  const std::string gltf = fileBytes(testing::testDataPath("two_tetrahedra.gltf"));
  const std::string bin = fileBytes(testing::testDataPath("two_tetrahedra.glb"));
  absl::StatusOr<MeshSoup> a = parseGltf(gltf, false, {});
  absl::StatusOr<MeshSoup> b = parseGltf(bin, true, {});
  ASSERT_TRUE(a.ok()) << a.status();
  ASSERT_TRUE(b.ok()) << b.status();
  EXPECT_EQ(a->positions, b->positions);
  EXPECT_EQ(a->triangles, b->triangles);
}

TEST(GltfParser, TheCommittedSceneInstancesItsMeshTwiceAndSkipsLines) {
  absl::StatusOr<LoadedMesh> m = readMesh(testing::testDataPath("two_tetrahedra.glb"));
  ASSERT_TRUE(m.ok()) << m.status();
  EXPECT_EQ(m->mesh.numVertices(), 8);
  EXPECT_EQ(m->mesh.numFaces(), 8);
  // The first instance is moved by (3, 0, 0); the second is lifted by 0.5, then scaled by 2 and
  // turned about z, so its centroid is (0, 0, 1).
  const Eigen::RowVector3d first = m->mesh.V.topRows(4).colwise().mean();
  const Eigen::RowVector3d second = m->mesh.V.bottomRows(4).colwise().mean();
  EXPECT_NEAR((first - Eigen::RowVector3d(3, 0, 0)).norm(), 0, 1e-6);
  EXPECT_NEAR((second - Eigen::RowVector3d(0, 0, 1)).norm(), 0, 1e-6);
  // Scaled by 2: each vertex of the second instance is 2 * sqrt(3) from its centroid.
  for (int v = 4; v < 8; ++v) EXPECT_NEAR((m->mesh.V.row(v) - second).norm(), 2 * std::sqrt(3.0), 1e-6);
}

TEST(GltfParser, RefusesExternalBuffersWithoutReadingThem) {
  Asset a = triangleAsset(kTriangle, {0, 1, 2});
  for (const char* uri : {"/etc/passwd", "../../etc/passwd", "file:///etc/passwd", "mesh.bin", "~/x.bin"}) {
    json doc = a.doc;
    doc["buffers"][0]["uri"] = uri;
    absl::StatusOr<MeshSoup> soup = parseGltf(doc.dump(), false, {});
    ASSERT_FALSE(soup.ok()) << uri;
    EXPECT_EQ(soup.status().code(), absl::StatusCode::kInvalidArgument) << uri;
    EXPECT_EQ(std::string(soup.status().message()).find("root:"), std::string::npos) << soup.status();
  }
}

TEST(GltfParser, RefusesAccessorsOutsideTheirBuffer) {
  Asset a = triangleAsset(kTriangle, {0, 1, 2});
  a.doc["accessors"][0]["count"] = 1000000;
  absl::StatusOr<MeshSoup> soup = parseGltf(glb(a), true, {});
  ASSERT_FALSE(soup.ok());
  EXPECT_EQ(soup.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(std::string(soup.status().message()).find("accessor"), std::string::npos) << soup.status();

  Asset b = triangleAsset(kTriangle, {0, 1, 2});
  b.doc["bufferViews"][0]["byteStride"] = 1 << 20;
  EXPECT_EQ(parseGltf(glb(b), true, {}).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(GltfParser, RefusesIndicesOutOfRangeAndBadLayouts) {
  absl::StatusOr<MeshSoup> soup = parseGltf(glb(triangleAsset(kTriangle, {0, 1, 7})), true, {});
  ASSERT_FALSE(soup.ok());
  EXPECT_NE(std::string(soup.status().message()).find("index 2 is 7"), std::string::npos) << soup.status();
  Asset a = triangleAsset(kTriangle, {0, 1, 2});
  a.doc["accessors"][0]["type"] = "VEC2";
  EXPECT_EQ(parseGltf(glb(a), true, {}).status().code(), absl::StatusCode::kInvalidArgument);
  Asset b = triangleAsset(kTriangle, {0, 1, 2});
  b.doc["accessors"][0]["componentType"] = 5123;  // unsigned short positions
  EXPECT_EQ(parseGltf(glb(b), true, {}).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(GltfParser, RefusesCyclesAndSharedChildren) {
  Asset a = triangleAsset(kTriangle, {0, 1, 2});
  a.doc["nodes"] = {{{"mesh", 0}, {"children", {1}}}, {{"children", {0}}}};
  absl::StatusOr<MeshSoup> cycle = parseGltf(glb(a), true, {});
  ASSERT_FALSE(cycle.ok());
  EXPECT_NE(std::string(cycle.status().message()).find("not a tree"), std::string::npos) << cycle.status();
  // A deep chain is walked without recursion.
  json nodes = json::array();
  for (int k = 0; k < 20000; ++k) nodes.push_back({{"children", {k + 1}}});
  nodes.push_back({{"mesh", 0}});
  a.doc["nodes"] = nodes;
  absl::StatusOr<MeshSoup> deep = parseGltf(glb(a), true, {});
  ASSERT_TRUE(deep.ok()) << deep.status();
  EXPECT_EQ(deep->triangles.size(), 3u);
}

TEST(GltfParser, EnforcesTheLimits) {
  MeshLimits limits;
  limits.max_vertices = 2;
  EXPECT_EQ(parseGltf(glb(triangleAsset(kTriangle, {0, 1, 2})), true, limits).status().code(),
            absl::StatusCode::kInvalidArgument);
  // A mesh instanced by many nodes counts every instance.
  Asset a = triangleAsset(kTriangle, {0, 1, 2});
  a.doc["nodes"] = json::array();
  a.doc["scenes"][0]["nodes"] = json::array();
  for (int k = 0; k < 50; ++k) {
    a.doc["nodes"].push_back({{"mesh", 0}});
    a.doc["scenes"][0]["nodes"].push_back(k);
  }
  limits.max_vertices = 100;
  EXPECT_EQ(parseGltf(glb(a), true, limits).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(GltfParser, EveryTruncationIsACleanError) {
  const std::string bytes = fileBytes(testing::testDataPath("two_tetrahedra.glb"));
  for (size_t cut = 0; cut < bytes.size(); cut += 7) {
    absl::StatusOr<MeshSoup> soup = parseGltf(std::string_view(bytes).substr(0, cut), true, {});
    ASSERT_FALSE(soup.ok()) << cut;
    EXPECT_EQ(soup.status().code(), absl::StatusCode::kInvalidArgument) << cut;
  }
  const std::string text = fileBytes(testing::testDataPath("two_tetrahedra.gltf"));
  for (size_t cut = 0; cut + 2 < text.size(); cut += 37) {
    EXPECT_FALSE(parseGltf(std::string_view(text).substr(0, cut), false, {}).ok()) << cut;
  }
}

// A skinned triangle: joints as unsigned bytes into a skin of two named joint nodes, weights as
// floats (one vertex's not normalised); kept only when asked.
TEST(GltfParser, KeepsTheSkinsJointsAndWeightsWhenAsked) {
  Asset a = triangleAsset(kTriangle, {0, 1, 2});
  const size_t joints_offset = a.bin.size();
  const uint8_t joints[12] = {0, 1, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0};
  a.bin.append(reinterpret_cast<const char*>(joints), sizeof joints);
  const size_t weights_offset = a.bin.size();
  appendFloats(a.bin, {0.75f, 0.25f, 0, 0, 1, 0, 0, 0, 2, 2, 0, 0});
  a.doc["bufferViews"].push_back({{"buffer", 0}, {"byteOffset", joints_offset}, {"byteLength", 12}});
  a.doc["bufferViews"].push_back({{"buffer", 0}, {"byteOffset", weights_offset}, {"byteLength", 48}});
  a.doc["buffers"][0]["byteLength"] = a.bin.size();
  a.doc["accessors"].push_back({{"bufferView", 2}, {"componentType", 5121}, {"count", 3}, {"type", "VEC4"}});
  a.doc["accessors"].push_back({{"bufferView", 3}, {"componentType", 5126}, {"count", 3}, {"type", "VEC4"}});
  a.doc["meshes"][0]["primitives"][0]["attributes"]["JOINTS_0"] = 2;
  a.doc["meshes"][0]["primitives"][0]["attributes"]["WEIGHTS_0"] = 3;
  a.doc["nodes"] = {{{"mesh", 0}, {"skin", 0}}, {{"name", "root"}, {"children", {2}}}, {{"name", "tip"}}};
  a.doc["scenes"][0]["nodes"] = {0, 1};
  a.doc["skins"] = {{{"joints", {1, 2}}}};
  const std::string bytes = glb(a);

  absl::StatusOr<MeshSoup> plain = parseGltf(bytes, true, {});
  ASSERT_TRUE(plain.ok()) << plain.status();
  EXPECT_TRUE(plain->skin.empty());
  absl::StatusOr<MeshSoup> soup = parseGltf(bytes, true, {}, {}, /*keep_skin=*/true);
  ASSERT_TRUE(soup.ok()) << soup.status();
  EXPECT_EQ(soup->skin.joint_names, (std::vector<std::string>{"root", "tip"}));
  EXPECT_EQ(soup->skin.joints, (std::vector<int32_t>{0, 1, -1, -1, 1, -1, -1, -1, 0, 1, -1, -1}));
  EXPECT_EQ(soup->skin.weights, (std::vector<float>{0.75f, 0.25f, 0, 0, 1, 0, 0, 0, 0.5f, 0.5f, 0, 0}));

  // Through the reader, for an upload: the skin stays per vertex of the file.
  MeshReadOptions o;
  o.format = MeshFormat::kGlb;
  o.keep_skin = true;
  absl::StatusOr<LoadedMesh> m = readMeshFromBytes(bytes, o);
  ASSERT_TRUE(m.ok()) << m.status();
  EXPECT_EQ(m->skin.joints.size(), 12u);

  // A joint index outside the skin is refused, naming the vertex.
  a.bin[joints_offset + 4] = 7;
  absl::StatusOr<MeshSoup> bad = parseGltf(glb(a), true, {}, {}, true);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(std::string(bad.status().message()).find("vertex 1 names joint 7"), std::string::npos) << bad.status();
}

TEST(GltfParser, UploadsThroughTheSameReaderAsEveryFormat) {
  MeshReadOptions o;
  o.format = MeshFormat::kGlb;
  absl::StatusOr<LoadedMesh> m = readMeshFromBytes(fileBytes(testing::testDataPath("two_tetrahedra.glb")), o);
  ASSERT_TRUE(m.ok()) << m.status();
  EXPECT_EQ(m->face_map.size(), 8u);
  EXPECT_EQ(m->triangle_face.size(), 8u);
  EXPECT_EQ(parseMeshFormat("GLB").value(), MeshFormat::kGlb);
  EXPECT_EQ(parseMeshFormat(".gltf").value(), MeshFormat::kGltf);
  EXPECT_EQ(formatFromPath("a/b.glb").value(), MeshFormat::kGlb);
}

}  // namespace
}  // namespace meshattn::geometry
