#include "server/upload_session.h"

#include <gtest/gtest.h>

#include "worker/runtime/status_details.h"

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
  EXPECT_EQ(runtime::fieldOf(big), std::optional<std::string>("chunk"));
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
  UploadSession short_one;
  ASSERT_TRUE(short_one.begin(spec).ok());
  ASSERT_TRUE(short_one.append(std::string(reinterpret_cast<const char*>(v), sizeof v)).ok());
  EXPECT_EQ(short_one.finish().status().code(), absl::StatusCode::kInvalidArgument);
  ASSERT_TRUE(s.append(std::string(reinterpret_cast<const char*>(f), sizeof f)).ok());
  auto m = s.finish();
  ASSERT_TRUE(m.ok()) << m.status();
  EXPECT_EQ(m->mesh.numVertices(), 3);
}

TEST(UploadSession, NamesAreBounded) {
  UploadLimits limits;
  limits.max_name_bytes = 8;
  UploadSession s(limits);
  UploadSpec spec;
  spec.name = std::string(9, 'n');
  const absl::Status st = s.begin(spec);
  EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(runtime::fieldOf(st), std::optional<std::string>("metadata.name"));
  spec.name = std::string(8, 'n');
  EXPECT_TRUE(UploadSession(limits).begin(spec).ok());
}

TEST(UploadBudget, BoundsOpenUploadsAndTheirBytesAndReleasesThem) {
  UploadBudgetOptions o;
  o.max_open = 2;
  o.max_buffered_bytes = 10;
  o.retry_delay_seconds = 2;
  UploadBudget budget(o);
  {
    UploadSession a(UploadLimits{}, *budget.open());
    UploadSession b(UploadLimits{}, *budget.open());
    const absl::Status third = budget.open().status();
    EXPECT_EQ(third.code(), absl::StatusCode::kResourceExhausted);
    EXPECT_EQ(runtime::retryDelayOf(third), std::optional<double>(2));
    ASSERT_TRUE(a.begin(UploadSpec{}).ok());
    ASSERT_TRUE(b.begin(UploadSpec{}).ok());
    EXPECT_TRUE(a.append("123456").ok());
    const absl::Status over = b.append("12345");  // 6 + 5 > 10 across both uploads
    EXPECT_EQ(over.code(), absl::StatusCode::kResourceExhausted);
    EXPECT_TRUE(b.append("1234").ok());
    EXPECT_EQ(budget.bufferedBytes(), 10);
    EXPECT_EQ(budget.openUploads(), 2);
  }
  EXPECT_EQ(budget.bufferedBytes(), 0);
  EXPECT_EQ(budget.openUploads(), 0);
  EXPECT_TRUE(budget.open().ok());
}

TEST(UploadSession, CheckPointStopsTheParse) {
  UploadSession s;
  UploadSpec spec;
  ASSERT_TRUE(s.begin(spec).ok());
  std::string obj;
  for (int i = 0; i < 70000; ++i) obj += "v 0 0 0\n";
  ASSERT_TRUE(s.append(obj.substr(0, 500000)).ok());
  auto m = s.finish([] { return absl::DeadlineExceededError("deadline"); });
  EXPECT_EQ(m.status().code(), absl::StatusCode::kDeadlineExceeded);
}

TEST(StatusDetails, RoundTrip) {
  absl::Status s =
      runtime::withRetryDelay(runtime::withReason(runtime::invalidField("pose", "wrong length"), "BAD_POSE"), 1.5);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(s.message(), "pose: wrong length");
  EXPECT_EQ(runtime::fieldOf(s), std::optional<std::string>("pose"));
  EXPECT_EQ(runtime::reasonOf(s), std::optional<std::string>("BAD_POSE"));
  EXPECT_EQ(runtime::retryDelayOf(s), std::optional<double>(1.5));
  EXPECT_FALSE(runtime::fieldOf(absl::InternalError("x")).has_value());
}

}  // namespace
}  // namespace meshattn::server
