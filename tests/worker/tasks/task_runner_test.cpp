// TaskRunner::validate names the offending field as data (runtime::fieldOf), not only in its
// message, so the gRPC layer's BadRequest detail does not depend on how a message is worded.
#include "worker/tasks/task_runner.h"

#include <gtest/gtest.h>

#include "worker/cache/operator_cache.h"
#include "worker/geometry/icosphere.h"
#include "worker/runtime/status_details.h"
#include "worker/tasks/model_registry.h"

namespace meshattn::tasks {
namespace {

class TaskRunnerValidation : public ::testing::Test {
 protected:
  TaskRunnerValidation()
      : cache_(cache::OperatorCacheOptions{}),
        models_(std::vector<std::shared_ptr<const ServedModel>>{}),
        runner_(cache_, models_) {
    mesh_.id = "m";
    mesh_.mesh = std::make_shared<const geometry::SurfaceMesh>(geometry::icosphere(1));
  }
  void expectField(const TaskSpec& spec, absl::StatusCode code, const std::string& field, const std::string& message) {
    const absl::Status s = runner_.validate(spec);
    EXPECT_EQ(s.code(), code) << s;
    EXPECT_EQ(runtime::fieldOf(s).value_or("(none)"), field) << s;
    EXPECT_EQ(s.message().substr(0, message.size()), message) << s;
  }
  cache::OperatorCache cache_;
  ModelRegistry models_;
  TaskRunner runner_;
  MeshRef mesh_;
};

TEST_F(TaskRunnerValidation, EveryRefusalCarriesItsField) {
  ComputeOperatorsTask ops{mesh_, {}, false};
  ops.operators.eigenpairs = 100000;
  expectField(ops, absl::StatusCode::kInvalidArgument, "operators.eigenpairs",
              "operators.eigenpairs: 100000 is outside [0, 512]");
  ComputeOperatorsTask no_mesh{MeshRef{"x", nullptr}, {}, false};
  expectField(no_mesh, absl::StatusCode::kInvalidArgument, "mesh_id", "mesh_id: no mesh");

  DescribeTask hks;
  hks.mesh = mesh_;
  hks.hks_times = 0;
  expectField(hks, absl::StatusCode::kInvalidArgument, "hks_times", "hks_times: 0 is outside [1, 256]");
  hks.hks_times = 8;
  hks.operators.eigenpairs = 1;
  expectField(hks, absl::StatusCode::kInvalidArgument, "operators.eigenpairs",
              "operators.eigenpairs: exact HKS needs at least 2");
  DescribeTask signals;
  signals.mesh = mesh_;
  signals.kind = DescriptorKind::kCanonicalSignals;
  expectField(signals, absl::StatusCode::kNotFound, "model", "model: ");  // no signals model here

  CorrespondTask c;
  c.source = mesh_;
  c.target = MeshRef{"y", nullptr};
  expectField(c, absl::StatusCode::kInvalidArgument, "target_mesh_id", "target_mesh_id: no mesh");
  EXPECT_TRUE(runner_.validate(ComputeOperatorsTask{mesh_, {}, false}).ok());
}

}  // namespace
}  // namespace meshattn::tasks
