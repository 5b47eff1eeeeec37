// TaskRunner::validate names the offending field as data (runtime::fieldOf), not only in its
// message, so the gRPC layer's BadRequest detail does not depend on how a message is worded.
#include "worker/tasks/task_runner.h"

#include <gtest/gtest.h>
#include <omp.h>

#include <string_view>

#include "worker/cache/operator_cache.h"
#include "worker/geometry/icosphere.h"
#include "worker/nn/model.h"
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

std::shared_ptr<const ServedModel> servedModel(const std::string& name, const std::string& config, bool is_default) {
  ServedModel m;
  m.card.name = name;
  m.card.version = "1";
  m.card.task = ModelTask::kSignals;
  m.card.is_default = is_default;
  m.model = nn::MeshModel(*nn::parseModelConfig(config));
  m.model->eval();
  return std::make_shared<const ServedModel>(std::move(m));
}

// A request that leaves the eigenpairs unset computes none for a model that needs none (PoissonNet
// on xyz), and the usual 128 for a DiffusionNet model, for exact HKS and for ComputeOperators; a
// request that names a count gets it.
TEST(TaskRunnerOperators, UnsetEigenpairsAreWhatTheTaskNeeds) {
  cache::OperatorCache cache(cache::OperatorCacheOptions{});
  const ModelRegistry models({servedModel("poisson", R"({"width": 8, "blocks": 1, "out_channels": 4})", true),
                              servedModel("diffusion", R"({"backbone": "diffusionnet", "width": 8, "blocks": 1,
                                                            "out_channels": 4})",
                                          false)});
  TaskRunner runner(cache, models);
  MeshRef mesh{"m", std::make_shared<const geometry::SurfaceMesh>(geometry::icosphere(2))};
  OperatorRequest unset;
  unset.eigenpairs_as_needed = true;
  DescribeTask signals;
  signals.mesh = mesh;
  signals.kind = DescriptorKind::kCanonicalSignals;
  signals.operators = unset;
  EXPECT_EQ(runner.neededOperators(signals).eigenpairs, 0);
  DescribeTask diffusion = signals;
  diffusion.model = "diffusion";
  EXPECT_EQ(runner.neededOperators(diffusion).eigenpairs, 128);
  DescribeTask hks = signals;
  hks.kind = DescriptorKind::kExactHks;
  EXPECT_EQ(runner.neededOperators(hks).eigenpairs, 128);
  EXPECT_EQ(runner.neededOperators(ComputeOperatorsTask{mesh, unset, false}).eigenpairs, 128);
  DescribeTask named = signals;
  named.operators = OperatorRequest{};  // 128, named by the request
  EXPECT_EQ(runner.neededOperators(named).eigenpairs, 128);

  // Run: the PoissonNet signals model reads and computes the intrinsic tier only (no eigenpairs,
  // no vertex gradients), and that is what is cached.
  absl::StatusOr<TaskResult> r = runner.run(signals, {});
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->arrays.at(0).rows, mesh.mesh->numVertices());
  const std::vector<std::string> intrinsic = {"intrinsic"};
  EXPECT_EQ(r->operator_tiers, intrinsic);
  EXPECT_EQ(r->operator_tiers_computed, intrinsic);
  EXPECT_FALSE(r->operators_cached);
  EXPECT_EQ(r->operator_stages.seconds.count("laplacian"), 1u);
  EXPECT_EQ(r->operator_stages.seconds.count("frames_gradients"), 0u);
  EXPECT_EQ(r->operator_stages.seconds.count("eigenpairs"), 0u);
  geometry::OperatorOptions none;
  none.eigen.k = 0;
  none.vertex_operators = false;
  EXPECT_EQ(runner.operatorOptionsFor(signals).vertex_operators, false);
  absl::StatusOr<cache::OperatorSetPtr> cached = cache.lookup(*mesh.mesh, none);
  ASSERT_TRUE(cached.ok());
  EXPECT_EQ((*cached)->eigenbasis.values.size(), 0);
  EXPECT_EQ((*cached)->vertex_gradient.grad_x.size(), 0);
  geometry::OperatorOptions full;
  full.eigen.k = 128;
  EXPECT_EQ(cache.lookup(*mesh.mesh, full).status().code(), absl::StatusCode::kNotFound);
  // The DiffusionNet model adds the vertex and eigenpair tiers to the cached intrinsic one.
  absl::StatusOr<TaskResult> d = runner.run(diffusion, {});
  ASSERT_TRUE(d.ok()) << d.status();
  EXPECT_EQ(d->operator_tiers, (std::vector<std::string>{"intrinsic", "vertex", "eigenpairs"}));
  EXPECT_EQ(d->operator_tiers_computed, (std::vector<std::string>{"vertex", "eigenpairs"}));
  EXPECT_EQ(d->operator_stages.seconds.count("laplacian"), 0u);
  EXPECT_EQ(d->operator_stages.seconds.count("frames_gradients"), 1u);
  EXPECT_EQ(d->operator_stages.seconds.count("eigenpairs"), 1u);
  EXPECT_TRUE(cache.lookup(*mesh.mesh, full).ok());
  // Exact HKS reads the intrinsic tier and the eigenpairs, both cached now.
  absl::StatusOr<TaskResult> h = runner.run(hks, {});
  ASSERT_TRUE(h.ok()) << h.status();
  EXPECT_EQ(h->operator_tiers, (std::vector<std::string>{"intrinsic", "eigenpairs"}));
  EXPECT_TRUE(h->operator_tiers_computed.empty());
  EXPECT_TRUE(h->operators_cached);
  EXPECT_TRUE(runner.operatorOptionsFor(ComputeOperatorsTask{mesh, unset, false}).vertex_operators);
}

// A model on a mesh below single_thread_below_vertices runs on one thread (its progress check
// points run inside the forward, on the worker's thread, and see the OpenMP count); above it, on
// the worker's budget; the budget is restored after the task either way.
TEST(TaskRunnerThreads, SmallMeshesRunTheirModelOnOneThread) {
  cache::OperatorCache cache(cache::OperatorCacheOptions{});
  const ModelRegistry models({servedModel("poisson", R"({"width": 8, "blocks": 2, "out_channels": 4})", true)});
  TaskRunnerOptions options;
  options.single_thread_below_vertices = 200;
  TaskRunner runner(cache, models, options);
  omp_set_num_threads(2);
  auto threadsInModel = [&](int subdivisions) {
    DescribeTask signals;
    signals.mesh = MeshRef{"m", std::make_shared<const geometry::SurfaceMesh>(geometry::icosphere(subdivisions))};
    signals.kind = DescriptorKind::kCanonicalSignals;
    int seen = -1;
    geometry::Progress progress;
    progress.report = [&](std::string_view stage, double) {
      if (stage == "model") seen = omp_get_max_threads();
    };
    EXPECT_TRUE(runner.run(signals, progress).ok());
    return seen;
  };
  EXPECT_EQ(threadsInModel(2), 1);  // 162 vertices
  EXPECT_EQ(omp_get_max_threads(), 2);
  EXPECT_EQ(threadsInModel(3), 2);  // 642 vertices
  EXPECT_EQ(omp_get_max_threads(), 2);
}

}  // namespace
}  // namespace meshattn::tasks
