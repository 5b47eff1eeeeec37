#include "worker/tasks/task_codec.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>

namespace meshattn::tasks {
namespace {

TaskSpec roundTrip(const TaskSpec& spec) {
  auto back = decodeTaskSpec(encodeTaskSpec(spec));
  EXPECT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(encodeTaskSpec(*back), encodeTaskSpec(spec));
  return *back;
}

TEST(TaskCodecTest, EverySpecRoundTripsWithMeshesByIdOnly) {
  OperatorRequest robust{geometry::OperatorMode::kRobust, 32, true};
  auto mesh = std::make_shared<geometry::SurfaceMesh>();
  const TaskSpec ops = roundTrip(ComputeOperatorsTask{{"m1", mesh}, robust, true});
  const auto& o = std::get<ComputeOperatorsTask>(ops);
  EXPECT_EQ(o.mesh.id, "m1");
  EXPECT_EQ(o.mesh.mesh, nullptr);  // the runner resolves it
  EXPECT_EQ(o.operators.mode, geometry::OperatorMode::kRobust);
  EXPECT_EQ(o.operators.eigenpairs, 32);
  EXPECT_TRUE(o.operators.eigenpairs_as_needed);
  EXPECT_TRUE(o.return_eigenvalues);

  const TaskSpec d = roundTrip(DescribeTask{{"m2", mesh}, DescriptorKind::kFeatures, "hand-signals@2", 8, true, {}});
  EXPECT_EQ(std::get<DescribeTask>(d).kind, DescriptorKind::kFeatures);
  EXPECT_EQ(std::get<DescribeTask>(d).model, "hand-signals@2");
  EXPECT_EQ(std::get<DescribeTask>(d).hks_times, 8);

  const std::vector<float> pose = {0.1f, -1e-7f, 3.14159274f, std::nextafter(1.0f, 2.0f)};
  const TaskSpec f = roundTrip(DeformTask{{"m3", mesh}, pose, "", {}});
  EXPECT_EQ(std::get<DeformTask>(f).pose, pose);  // floats bit for bit

  const TaskSpec c = roundTrip(CorrespondTask{{"a", mesh}, {"b", mesh}, "", true, 12, {}});
  EXPECT_EQ(std::get<CorrespondTask>(c).source.id, "a");
  EXPECT_EQ(std::get<CorrespondTask>(c).target.id, "b");
  EXPECT_TRUE(std::get<CorrespondTask>(c).use_hks);
}

// A request's upload ids (results in the caller's vertex order) travel with the spec; a spec
// without them (as older front ends wrote) decodes with none.
TEST(TaskCodecTest, UploadIdsRoundTrip) {
  auto mesh = std::make_shared<geometry::SurfaceMesh>();
  const std::string up(64, 'a'), other(64, 'b');
  const TaskSpec d = roundTrip(DescribeTask{{"m", mesh, up}, DescriptorKind::kExactHks, "", 4, false, {}});
  EXPECT_EQ(std::get<DescribeTask>(d).mesh.upload_id, up);
  const TaskSpec c = roundTrip(CorrespondTask{{"a", mesh, up}, {"b", mesh, other}, "", true, 12, {}});
  EXPECT_EQ(std::get<CorrespondTask>(c).source.upload_id, up);
  EXPECT_EQ(std::get<CorrespondTask>(c).target.upload_id, other);
  const TaskSpec plain = roundTrip(DeformTask{{"m", mesh}, {0.f}, "", {}});
  EXPECT_TRUE(std::get<DeformTask>(plain).mesh.upload_id.empty());
  EXPECT_EQ(encodeTaskSpec(plain).find("upload"), std::string::npos);
}

TEST(TaskCodecTest, MalformedSpecsNameTheProblem) {
  EXPECT_TRUE(absl::IsInvalidArgument(decodeTaskSpec("not json").status()));
  EXPECT_TRUE(absl::IsInvalidArgument(decodeTaskSpec("[]").status()));
  auto unknown = decodeTaskSpec(R"({"task": "paint"})");
  ASSERT_TRUE(absl::IsInvalidArgument(unknown.status()));
  EXPECT_NE(unknown.status().message().find("task"), std::string::npos);
  auto missing = decodeTaskSpec(R"({"task": "deform", "mesh": "m"})");
  ASSERT_TRUE(absl::IsInvalidArgument(missing.status()));
  EXPECT_NE(missing.status().message().find("pose"), std::string::npos) << missing.status();
  auto wrong = decodeTaskSpec(
      R"({"task": "compute_operators", "mesh": 7, "return_eigenvalues": false,
          "operators": {"mode": "strict", "eigenpairs": 1, "eigenpairs_as_needed": false}})");
  ASSERT_TRUE(absl::IsInvalidArgument(wrong.status()));
  EXPECT_NE(wrong.status().message().find("\"mesh\" has the wrong type"), std::string::npos) << wrong.status();
}

TaskResult sampleResult() {
  TaskResult r;
  r.arrays.push_back({"hks", 3, 2, {1.0f, -2.5f, std::numeric_limits<float>::denorm_min(), 4, 5, 6}, {}});
  r.arrays.push_back({"match", 2, 1, {}, {7, int64_t{1} << 40}});
  r.arrays.push_back({"empty", 0, 4, {}, {}});
  r.mesh_id = "abc";
  r.model = "hks@1";
  r.operators_cached = false;
  r.operator_tiers = {"intrinsic", "vertex", "eigenpairs"};
  r.operator_tiers_computed = {"eigenpairs"};
  r.operator_stages.seconds = {{"eigenbasis", 0.25}, {"laplacian", 1.0 / 3.0}};
  r.operator_seconds = 0.3;
  r.model_seconds = 0.1;
  r.compute_seconds = 0.45;
  r.num_vertices = 3;
  r.num_faces = 1;
  r.eigenvalues = {0, 1e-300, 2.5};
  r.scalars = {{"chamfer", 0.125}};
  return r;
}

TEST(TaskCodecTest, ResultsRoundTripBitForBit) {
  const TaskResult r = sampleResult();
  const std::string bytes = encodeTaskResult(r);
  auto back = decodeTaskResult(bytes);
  ASSERT_TRUE(back.ok()) << back.status();
  ASSERT_EQ(back->arrays.size(), 3u);
  EXPECT_EQ(std::memcmp(back->arrays[0].values.data(), r.arrays[0].values.data(), 6 * sizeof(float)), 0);
  EXPECT_EQ(back->arrays[1].indices, r.arrays[1].indices);
  EXPECT_EQ(back->arrays[2].columns, 4);
  EXPECT_EQ(back->operator_stages.seconds, r.operator_stages.seconds);
  EXPECT_EQ(back->eigenvalues, r.eigenvalues);
  EXPECT_EQ(back->scalars, r.scalars);
  EXPECT_EQ(back->model, "hks@1");
  EXPECT_FALSE(back->operators_cached);
  EXPECT_EQ(back->operator_tiers, r.operator_tiers);
  EXPECT_EQ(back->operator_tiers_computed, r.operator_tiers_computed);
  EXPECT_EQ(encodeTaskResult(*back), bytes);
}

TEST(TaskCodecTest, DamagedResultsAreDataLossNeverData) {
  const std::string bytes = encodeTaskResult(sampleResult());
  for (size_t cut : {size_t{0}, size_t{4}, size_t{8}, size_t{20}, bytes.size() - 1}) {
    EXPECT_TRUE(absl::IsDataLoss(decodeTaskResult(bytes.substr(0, cut)).status())) << cut;
  }
  EXPECT_TRUE(absl::IsDataLoss(decodeTaskResult(bytes + "x").status()));
  std::string huge = bytes;
  huge[0] = '\xff';  // a header length past the end
  EXPECT_TRUE(absl::IsDataLoss(decodeTaskResult(huge).status()));
}

}  // namespace
}  // namespace meshattn::tasks
