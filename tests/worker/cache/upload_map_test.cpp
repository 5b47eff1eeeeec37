#include "worker/cache/upload_map.h"

#include <gtest/gtest.h>

namespace meshattn::cache {
namespace {

UploadMap sample() {
  UploadMap m;
  m.mesh_id = std::string(64, 'e');
  m.vertex_map = {-1, 0, 1, 2, 1};  // vertex 0 dropped, 4 welded into 2's row
  m.face_map = {0, -1, 1};          // face 1 collapsed
  m.triangle_face = {0, 2};
  return m;
}

TEST(UploadMap, RoundTripsAndItsIdIsItsContent) {
  const UploadMap m = sample();
  const std::string bytes = encodeUploadMap(m);
  absl::StatusOr<UploadMap> back = decodeUploadMap(bytes, "upload");
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->mesh_id, m.mesh_id);
  EXPECT_EQ(back->vertex_map, m.vertex_map);
  EXPECT_EQ(back->face_map, m.face_map);
  EXPECT_EQ(back->triangle_face, m.triangle_face);
  EXPECT_EQ(uploadId(bytes).size(), 64u);
  EXPECT_EQ(uploadId(bytes), uploadId(encodeUploadMap(m)));
  UploadMap other = m;
  other.vertex_map[4] = 0;
  EXPECT_NE(uploadId(encodeUploadMap(other)), uploadId(bytes));
}

TEST(UploadMap, AKeptSkinRoundTrips) {
  UploadMap m = sample();
  m.skin.joint_names = {"root", "a joint"};
  m.skin.joints.assign(20, -1);
  m.skin.weights.assign(20, 0.0f);
  m.skin.joints[0] = 1;
  m.skin.weights[0] = 1.0f;
  const std::string bytes = encodeUploadMap(m);
  absl::StatusOr<UploadMap> back = decodeUploadMap(bytes, "upload");
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->skin.joint_names, m.skin.joint_names);
  EXPECT_EQ(back->skin.joints, m.skin.joints);
  EXPECT_EQ(back->skin.weights, m.skin.weights);
  EXPECT_NE(uploadId(bytes), uploadId(encodeUploadMap(sample())));
}

TEST(UploadMap, DamageIsDataLossNamingIt) {
  std::string bytes = encodeUploadMap(sample());
  for (size_t at : {size_t{0}, size_t{20}, bytes.size() / 2, bytes.size() - 1}) {
    std::string bad = bytes;
    bad[at] ^= 0x10;
    absl::StatusOr<UploadMap> m = decodeUploadMap(bad, "upload x");
    ASSERT_FALSE(m.ok()) << at;
    EXPECT_EQ(m.status().code(), absl::StatusCode::kDataLoss);
    EXPECT_NE(std::string(m.status().message()).find("upload x"), std::string::npos);
  }
  EXPECT_EQ(decodeUploadMap(bytes.substr(0, 30), "u").status().code(), absl::StatusCode::kDataLoss);
}

// An upload that keeps every vertex and face in place is stored as counts alone; maps that move
// rows take 4 bytes a row.
TEST(UploadMap, IdentityMapsCostAFewBytes) {
  UploadMap m;
  m.mesh_id = std::string(64, 'a');
  for (int64_t i = 0; i < 100000; ++i) m.vertex_map.push_back(i);
  for (int64_t i = 0; i < 200000; ++i) m.face_map.push_back(i);
  m.triangle_face = m.face_map;
  const std::string identity = encodeUploadMap(m);
  EXPECT_LT(identity.size(), 200u);
  absl::StatusOr<UploadMap> back = decodeUploadMap(identity, "upload");
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->vertex_map, m.vertex_map);
  EXPECT_EQ(back->face_map, m.face_map);
  m.vertex_map[7] = -1;
  const std::string moved = encodeUploadMap(m);
  EXPECT_GT(moved.size(), 4u * 100000);
  EXPECT_LT(moved.size(), 4u * 100000 + 200);
  EXPECT_EQ(decodeUploadMap(moved, "upload")->vertex_map, m.vertex_map);
}

TEST(UploadMap, FirstUploadedVertexInvertsTheMap) {
  EXPECT_EQ(sample().firstUploadedVertex(3), (std::vector<int64_t>{1, 2, 3}));
}

}  // namespace
}  // namespace meshattn::cache
