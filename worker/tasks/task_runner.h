// TaskRunner: runs one task on the worker side: operators through the cache, then HKS, a model's
// forward pass or a correspondence search, into a TaskResult.
//
// Thread safe: several workers share one runner. Mesh tensors (float copies of the operators and
// the Poisson factor) are kept in a small LRU keyed by the operator cache key, so a repeated
// request on a cached mesh does no setup work. `progress` is checked between stages and inside the
// operators and the network (cancellation and deadlines stop the work there).
#pragma once

#include <list>
#include <map>
#include <memory>
#include <mutex>
#include <string>

#include "absl/status/statusor.h"
#include "worker/cache/operator_cache.h"
#include "worker/geometry/progress.h"
#include "worker/nn/mesh_tensors.h"
#include "worker/pool/worker_pool.h"
#include "worker/tasks/model_registry.h"
#include "worker/tasks/task.h"
#include "worker/tasks/task_runner_options.h"

namespace meshattn::tasks {

class TaskRunner : public pool::JobExecutor {
 public:
  TaskRunner(cache::OperatorCache& cache, const ModelRegistry& models, TaskRunnerOptions options = {});

  // Checks what can be checked before queueing: models exist and fit the task, pose length,
  // option ranges (INVALID_ARGUMENT with the field, or NOT_FOUND), and that the task's estimated
  // peak memory fits the memory budget (RESOURCE_EXHAUSTED naming the estimate and the budget).
  absl::Status validate(const TaskSpec& spec) const;

  // The peak memory a task is estimated to need while it runs (its meshes must be resolved):
  // operators (geometry::estimateOperatorPeakBytes), network activations, the search's block.
  int64_t estimatePeakBytes(const TaskSpec& spec) const;
  // The operators a task computes: its request, except that one which left the eigenpairs unset
  // (OperatorRequest::eigenpairs_as_needed) computes none when the task's model needs none.
  OperatorRequest neededOperators(const TaskSpec& spec) const;
  // The operator options (and so the tiers) a task computes: neededOperators' eigenpairs, and the
  // vertex tier only for ComputeOperators and DiffusionNet models (PoissonNet, HKS and the
  // correspondence search read the intrinsic tier and the eigenpairs).
  geometry::OperatorOptions operatorOptionsFor(const TaskSpec& spec) const;
  // The model a task runs (its name, or its task's default when it names none); nullptr for a
  // task that runs none (operators, exact HKS, HKS correspondence) or names an unknown one.
  std::shared_ptr<const ServedModel> modelOf(const TaskSpec& spec) const;
  int64_t memoryBudgetBytes() const { return memory_budget_; }
  // JobExecutor: what the pool reserves from the budget while the job runs.
  int64_t reservationBytes(const pool::Job& job) override;
  // Removes from the cache (memory and disk) every operator set of a mesh, once the mesh is deleted
  // (the mesh id is its content digest, the cache's folder for it).
  void forgetMesh(const std::string& mesh_id);

  // Runs a task. Errors: INVALID_ARGUMENT for a mesh the operators refuse, CANCELLED when
  // `progress` reports cancellation, INTERNAL for a bug.
  absl::StatusOr<TaskResult> run(const TaskSpec& spec, const geometry::Progress& progress);

  // JobExecutor: sets a worker thread's OpenMP (and so LibTorch, OpenBLAS, CHOLMOD) thread
  // count; runs a job's spec with the job's progress (cancellation, deadline).
  void prepareThread(int threads) override;
  absl::StatusOr<TaskResult> execute(pool::Job& job) override;

 private:
  absl::Status validateFields(const TaskSpec& spec) const;

  struct Prepared {
    std::string key;  // operator cache key (hex)
    cache::OperatorSetPtr ops;
  };
  // The task code returns statuses; what geometry and LibTorch throw is mapped once, in run().
  absl::StatusOr<Prepared> operators(const MeshRef& mesh, const geometry::OperatorOptions& options,
                                     const geometry::Progress& progress, TaskResult* result);
  std::shared_ptr<const nn::MeshTensors> tensorsFor(const MeshRef& mesh, const Prepared& prepared);
  torch::Tensor predict(const ServedModel& model, const MeshRef& mesh, const Prepared& prepared,
                        const torch::Tensor& pose, const geometry::Progress& progress, TaskResult* result);

  absl::StatusOr<TaskResult> computeOperators(const ComputeOperatorsTask& task, const geometry::Progress& progress);
  absl::StatusOr<TaskResult> describe(const DescribeTask& task, const geometry::Progress& progress);
  absl::StatusOr<TaskResult> deform(const DeformTask& task, const geometry::Progress& progress);
  absl::StatusOr<TaskResult> correspond(const CorrespondTask& task, const geometry::Progress& progress);

  cache::OperatorCache& cache_;
  const ModelRegistry& models_;
  TaskRunnerOptions options_;
  int64_t memory_budget_;  // options_.memory_budget_bytes, or the default
  std::mutex tensors_mutex_;
  std::list<std::pair<std::string, std::shared_ptr<const nn::MeshTensors>>> tensors_;  // most recent first
};

// The operator options a request maps to, every tier included (the cache key uses them).
geometry::OperatorOptions operatorOptions(const OperatorRequest& request);

}  // namespace meshattn::tasks
