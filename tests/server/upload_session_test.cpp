#include "server/upload_session.h"

#include <gtest/gtest.h>

#include "server/status_details.h"

namespace meshattn::server {
namespace {

const std::string kTriangle = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n";

TEST(UploadSession, ChunksAreReassembled) {
  UploadSession s;
  ASSERT_TRUE(s.begin(UploadSpec{UploadFormat::kObj, "t", false, 0, int64_t(kTriangle.size())}).ok());
  for (size_t i = 0; i < kTriangle.size(); i += 5) ASSERT_TRUE(s.append(kTriangle.substr(i, 5)).ok());
  auto m = s.finish();
  ASSERT_TRUE(m.ok()) << m.status();
  EXPECT_EQ(m->mesh.numFaces(), 1);
  EXPECT_EQ(s.chunks(), int64_t((kTriangle.size() + 4) / 5));
}

TEST(UploadSession, LimitsAreCheckedAsBytesArrive) {
  UploadLimits limits;
  limits.max_chunk_bytes = 8;
  limits.max_upload_bytes = 20;
  UploadSession s(limits);
  EXPECT_EQ(s.append("x").code(), absl::StatusCode::kInvalidArgument);  // no metadata yet
  UploadSpec spec;
  spec.total_bytes = 100;
  EXPECT_EQ(s.begin(spec).code(), absl::StatusCode::kResourceExhausted);
  spec.total_bytes = 0;
  ASSERT_TRUE(s.begin(spec).ok());
  const absl::Status big = s.append(std::string(9, 'x'));
  EXPECT_EQ(big.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(fieldOf(big), std::optional<std::string>("chunk"));
  for (int i = 0; i < 2; ++i) ASSERT_TRUE(s.append(std::string(8, 'x')).ok());
  EXPECT_EQ(s.append(std::string(8, 'x')).code(), absl::StatusCode::kResourceExhausted);
}

TEST(UploadSession, RawArraysMustMatchTheirCounts) {
  UploadSpec spec;
  spec.format = UploadFormat::kRaw;
  UploadSession missing;
  EXPECT_EQ(missing.begin(spec).code(), absl::StatusCode::kInvalidArgument);
  spec.raw_vertex_count = 3;
  spec.raw_face_count = 1;
  UploadSession s;
  ASSERT_TRUE(s.begin(spec).ok());
  const double v[9] = {0, 0, 0, 1, 0, 0, 0, 1, 0};
  const int32_t f[3] = {0, 1, 2};
  ASSERT_TRUE(s.append(std::string(reinterpret_cast<const char*>(v), sizeof v)).ok());
  UploadSession short_one = s;
  EXPECT_EQ(short_one.finish().status().code(), absl::StatusCode::kInvalidArgument);
  ASSERT_TRUE(s.append(std::string(reinterpret_cast<const char*>(f), sizeof f)).ok());
  auto m = s.finish();
  ASSERT_TRUE(m.ok()) << m.status();
  EXPECT_EQ(m->mesh.numVertices(), 3);
}

TEST(StatusDetails, RoundTrip) {
  absl::Status s = withRetryDelay(withReason(invalidField("pose", "wrong length"), "BAD_POSE"), 1.5);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(s.message(), "pose: wrong length");
  EXPECT_EQ(fieldOf(s), std::optional<std::string>("pose"));
  EXPECT_EQ(reasonOf(s), std::optional<std::string>("BAD_POSE"));
  EXPECT_EQ(retryDelayOf(s), std::optional<double>(1.5));
  EXPECT_FALSE(fieldOf(absl::InternalError("x")).has_value());
}

}  // namespace
}  // namespace meshattn::server
