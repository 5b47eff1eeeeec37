#include "worker/geometry/mesh_parsers.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cstring>
#include <fstream>
#include <sstream>
#include <string>

#include "absl/strings/str_cat.h"
#include "tests/test_meshes.h"
#include "worker/geometry/icosphere.h"
#include "worker/geometry/mesh_io.h"

namespace meshattn::geometry {
namespace {

using ::testing::HasSubstr;

std::string fileBytes(const std::string& name) {
  std::ifstream in(testing::testDataPath(name), std::ios::binary);
  std::ostringstream out;
  out << in.rdbuf();
  return out.str();
}

// Messages are bounded and printable ASCII, whatever the input.
void expectCleanMessage(const absl::Status& s) {
  EXPECT_LE(s.message().size(), 400u) << s;
  for (char c : s.message()) EXPECT_TRUE(c >= 0x20 && c < 0x7f) << "byte " << int(c) << " in: " << s;
}

absl::StatusOr<MeshSoup> parseAs(MeshFormat format, std::string_view bytes, const MeshLimits& limits = {},
                                 const CheckPoint& check = {}) {
  switch (format) {
    case MeshFormat::kObj:
      return parseObj(bytes, limits, check);
    case MeshFormat::kPly:
      return parsePly(bytes, limits, check);
    case MeshFormat::kOff:
      return parseOff(bytes, limits, check);
    case MeshFormat::kStl:
      return parseStl(bytes, limits, check);
    case MeshFormat::kGltf:
    case MeshFormat::kGlb:
      return parseGltf(bytes, format == MeshFormat::kGlb, limits, check);
    case MeshFormat::kAuto:
      break;
  }
  return absl::InternalError("no format");
}

std::string binaryPlyTriangle(const char* list_type, const std::string& count_bytes) {
  std::string ply = absl::StrCat("ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\n",
                                 "property float y\nproperty float z\nelement face 1\nproperty list ", list_type,
                                 " int vertex_indices\nend_header\n");
  const float v[9] = {0, 0, 0, 1, 0, 0, 0, 1, 0};
  ply.append(reinterpret_cast<const char*>(v), sizeof v);
  ply += count_bytes;
  const int32_t idx[3] = {0, 1, 2};
  ply.append(reinterpret_cast<const char*>(idx), sizeof idx);
  return ply;
}

TEST(MeshParsers, OffFaceClaimingFourBillionCornersIsRefusedWithoutAllocating) {
  const std::string off = "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n4294967295 0 1 2\n";
  ASSERT_LT(off.size(), 50u);
  absl::StatusOr<MeshSoup> m = parseOff(off, {});
  ASSERT_EQ(m.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(m.status().message()), HasSubstr("face 0 declares 4294967295 corners"));
  // The same without the keyword (headerless OFF), and with a count that overflows int64.
  EXPECT_EQ(parseOff("3 1 0\n0 0 0\n1 0 0\n0 1 0\n4294967295 0 1 2\n", {}).status().code(),
            absl::StatusCode::kInvalidArgument);
  absl::StatusOr<MeshSoup> overflow = parseOff("OFF\n99999999999999999999999 1 0\n", {});
  EXPECT_EQ(overflow.status().code(), absl::StatusCode::kInvalidArgument);
  expectCleanMessage(overflow.status());
}

TEST(MeshParsers, PlyFaceListsWithHugeOrNegativeCountsAreRefused) {
  const uint32_t huge = 0xFFFFFFFFu;
  const int32_t minus_one = -1;
  absl::StatusOr<MeshSoup> u =
      parsePly(binaryPlyTriangle("uint", std::string(reinterpret_cast<const char*>(&huge), 4)), {});
  ASSERT_EQ(u.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(u.status().message()), HasSubstr("declares a list of 4294967295 values"));
  absl::StatusOr<MeshSoup> n =
      parsePly(binaryPlyTriangle("int", std::string(reinterpret_cast<const char*>(&minus_one), 4)), {});
  ASSERT_EQ(n.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(n.status().message()), HasSubstr("declares a list of -1 values"));
  const uint8_t three = 3;
  ASSERT_TRUE(parsePly(binaryPlyTriangle("uchar", std::string(reinterpret_cast<const char*>(&three), 1)), {}).ok());

  const std::string ascii =
      "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
      "element face 1\nproperty list uint int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n4294967295 0 1 2\n";
  EXPECT_EQ(parsePly(ascii, {}).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(MeshParsers, PlyWithoutEndHeaderEndsAtOnce) {
  absl::StatusOr<MeshSoup> m = parsePly("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n", {});
  ASSERT_EQ(m.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(m.status().message()), HasSubstr("no end_header"));
  // An endless header of comments is cut at the header limit, not read to the end.
  std::string endless = "ply\nformat ascii 1.0\n";
  while (endless.size() < (1u << 20)) endless += "comment xxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxx\n";
  EXPECT_THAT(std::string(parsePly(endless, {}).status().message()), HasSubstr("within its first 65536 bytes"));
}

TEST(MeshParsers, DeclaredCountsBeyondTheBytesOrLimitsAreRefused) {
  absl::StatusOr<MeshSoup> ply = parsePly(
      "ply\nformat binary_little_endian 1.0\nelement vertex 2000000\nproperty float x\nproperty float y\n"
      "property float z\nend_header\n",
      {});
  ASSERT_EQ(ply.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(ply.status().message()), HasSubstr("declares 2000000 \"vertex\" elements"));
  MeshLimits small;
  small.max_vertices = 10;
  EXPECT_THAT(std::string(parseOff("OFF\n11 1 0\n", small).status().message()), HasSubstr("over the limits"));
  std::string stl(80, ' ');
  const uint32_t count = 1000000;
  stl.append(reinterpret_cast<const char*>(&count), 4);
  EXPECT_THAT(std::string(parseStl(stl, {}).status().message()), HasSubstr("declares 1000000 triangles"));
}

TEST(MeshParsers, ObjNeverOpensReferencedFiles) {
  // mtllib naming a device that never ends (or a file of the server) is ignored, not opened.
  const std::string obj = "mtllib /dev/zero\nmtllib /etc/passwd\nusemtl x\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n";
  absl::StatusOr<MeshSoup> m = parseObj(obj, {});
  ASSERT_TRUE(m.ok()) << m.status();
  EXPECT_EQ(m->triangles.size(), 3u);
}

TEST(MeshParsers, ObjCornerFormsAndRelativeIndices) {
  const std::string obj = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvn 0 0 1\nf 1/1/1 2//1 3/1 -1\n";
  absl::StatusOr<MeshSoup> m = parseObj(obj, {});
  ASSERT_TRUE(m.ok()) << m.status();
  EXPECT_EQ(m->triangles, (std::vector<int64_t>{0, 1, 2, 0, 2, 3}));
  EXPECT_EQ(m->polygons_triangulated, 1);
  EXPECT_THAT(std::string(parseObj("v 0 0 0\nf 1 -5 1\n", {}).status().message()), HasSubstr("before the first"));
  EXPECT_THAT(std::string(parseObj("v 0 0 0\nf 0 1 1\n", {}).status().message()), HasSubstr("not a vertex index"));
  EXPECT_THAT(std::string(parseObj("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", {}).status().message()),
              HasSubstr("face 0 references vertex 8 but the mesh has 3 vertices"));
}

TEST(MeshParsers, OffVariants) {
  const std::string with_comments =
      "# made by CGAL\nOFF 3 1 0 # counts on the keyword line\n# a comment\n"
      "0 0 0\n\n1 0 0 # x\n0 1 0\n3 0 1 2 255 0 0\n";
  absl::StatusOr<MeshSoup> a = parseOff(with_comments, {});
  ASSERT_TRUE(a.ok()) << a.status();
  EXPECT_EQ(a->positions.size(), 9u);
  ASSERT_TRUE(parseOff("NOFF\n3 1 0\n0 0 0 0 0 1\n1 0 0 0 0 1\n0 1 0 0 0 1\n3 0 1 2\n", {}).ok());
  EXPECT_THAT(std::string(parseOff("4OFF\n3 1 0\n", {}).status().message()), HasSubstr("three-dimensional"));
  EXPECT_THAT(std::string(parseOff("OFF\n4 1 0\n0 0 0\n1 0 0\n0 1 0\n", {}).status().message()),
              HasSubstr("truncated"));

  // Binary OFF: big-endian counts, float32 coordinates, faces with a colour count.
  std::string bin = "OFF BINARY\n";
  auto put = [&](uint32_t u) {
    const char b[4] = {char(u >> 24), char(u >> 16), char(u >> 8), char(u)};
    bin.append(b, 4);
  };
  auto putf = [&](float f) {
    uint32_t u;
    std::memcpy(&u, &f, 4);
    put(u);
  };
  put(3), put(1), put(0);
  for (float f : {0.f, 0.f, 0.f, 1.f, 0.f, 0.f, 0.f, 1.f, 0.f}) putf(f);
  put(3), put(0), put(1), put(2), put(0);
  absl::StatusOr<MeshSoup> b = parseOff(bin, {});
  ASSERT_TRUE(b.ok()) << b.status();
  EXPECT_EQ(b->positions[3], 1.0);
  EXPECT_EQ(b->triangles, (std::vector<int64_t>{0, 1, 2}));
}

TEST(MeshParsers, StlThatStartsWithSolidButIsBinaryByItsSize) {
  std::string stl = "solid exported by a tool that writes binary STL with this header";
  stl.resize(80, ' ');
  const uint32_t count = 1;
  stl.append(reinterpret_cast<const char*>(&count), 4);
  const float t[12] = {0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1, 0};
  stl.append(reinterpret_cast<const char*>(t), sizeof t);
  stl.append(2, '\0');
  absl::StatusOr<MeshSoup> m = parseStl(stl, {});
  ASSERT_TRUE(m.ok()) << m.status();
  EXPECT_EQ(m->positions.size(), 9u);
  EXPECT_EQ(m->positions[3], 1.0);
}

TEST(MeshParsers, PlyBigEndianAndSkippedElements) {
  std::string ply =
      "ply\nformat binary_big_endian 1.0\ncomment x\nelement material 2\nproperty list uchar float rgb\n"
      "element vertex 3\nproperty double x\nproperty double y\nproperty double z\nproperty uchar red\n"
      "element face 1\nproperty uchar flags\nproperty list uchar uint vertex_indices\nend_header\n";
  auto be = [&](const void* p, int n) {
    std::string b(static_cast<const char*>(p), n);
    std::reverse(b.begin(), b.end());
    ply += b;
  };
  for (int m = 0; m < 2; ++m) {
    ply.push_back(char(1));
    const float f = 0.5f;
    be(&f, 4);
  }
  const double v[9] = {0, 0, 0, 2, 0, 0, 0, 2, 0};
  for (int i = 0; i < 3; ++i) {
    for (int c = 0; c < 3; ++c) be(&v[3 * i + c], 8);
    ply.push_back(char(7));
  }
  ply.push_back(char(0));
  ply.push_back(char(3));
  for (uint32_t i : {0u, 1u, 2u}) be(&i, 4);
  absl::StatusOr<MeshSoup> m = parsePly(ply, {});
  ASSERT_TRUE(m.ok()) << m.status();
  EXPECT_EQ(m->positions[3], 2.0);
  EXPECT_EQ(m->triangles, (std::vector<int64_t>{0, 1, 2}));
}

TEST(MeshParsers, CheckPointStopsAParseWithItsStatus) {
  std::string obj;
  for (int i = 0; i < 100000; ++i) obj += "v 0 0 0\n";
  int calls = 0;
  absl::StatusOr<MeshSoup> m = parseObj(obj, {}, [&] {
    ++calls;
    return absl::CancelledError("the upload was cancelled");
  });
  EXPECT_EQ(m.status().code(), absl::StatusCode::kCancelled);
  EXPECT_EQ(calls, 1);
}

TEST(MeshParsers, QuoteInputIsBoundedPrintableAscii) {
  EXPECT_EQ(quoteInput("ab\xff\x01\"c"), "\"ab???c\"");
  EXPECT_EQ(quoteInput(std::string(100, 'x'), 5), "\"xxxxx...\"");
}

// Every prefix of every committed mesh (an upload cut anywhere) parses or gives a clean error;
// none crashes, hangs or reads past its bytes (the sanitizer builds of scripts/fuzz check the last).
TEST(MeshParsers, EveryTruncationOfTheCommittedMeshesEndsCleanly) {
  const std::pair<const char*, MeshFormat> files[] = {{"torus.obj", MeshFormat::kObj},
                                                      {"disk.off", MeshFormat::kOff},
                                                      {"two_octahedra.ply", MeshFormat::kPly},
                                                      {"tetrahedron.stl", MeshFormat::kStl}};
  for (const auto& [name, format] : files) {
    const std::string bytes = fileBytes(name);
    ASSERT_FALSE(bytes.empty()) << name;
    ASSERT_TRUE(parseAs(format, bytes).ok()) << name;
    const size_t step = std::max<size_t>(1, bytes.size() / 2000);
    for (size_t n = 0; n < bytes.size(); n += step) {
      absl::StatusOr<MeshSoup> m = parseAs(format, std::string_view(bytes).substr(0, n));
      if (!m.ok()) {
        EXPECT_EQ(m.status().code(), absl::StatusCode::kInvalidArgument) << name << " cut at " << n;
        expectCleanMessage(m.status());
      }
    }
  }
}

TEST(MeshParsers, BinaryPlyRoundTripsInDoublePrecision) {
  const SurfaceMesh sphere = icosphere(2);
  MeshWriteOptions w;
  w.format = MeshFormat::kPly;
  absl::StatusOr<std::string> bytes = writeMeshToString(sphere, w);
  ASSERT_TRUE(bytes.ok());
  absl::StatusOr<MeshSoup> m = parsePly(*bytes, {});
  ASSERT_TRUE(m.ok()) << m.status();
  ASSERT_EQ(m->positions.size(), size_t(sphere.numVertices() * 3));
  for (int64_t i = 0; i < sphere.numVertices() * 3; ++i) EXPECT_EQ(m->positions[i], sphere.V.data()[i]);
}

}  // namespace
}  // namespace meshattn::geometry
