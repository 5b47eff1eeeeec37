// InferenceService: the service without gRPC. Owns the mesh store, the operator cache, the job
// queue, the worker pool and the job table; the gRPC handlers (grpc_service.h) translate protobuf
// to these calls and back, and tests drive it directly.
//
//   upload -> MeshStore          submit -> admission (validate, queue capacity) -> JobQueue
//   JobQueue -> WorkerPool -> TaskRunner (OperatorCache, ModelRegistry) -> Job result
//
// Errors are absl::Status with details from status_details.h (field, retry delay, reason).
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <deque>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "server/mesh_store.h"
#include "server/service_metrics.h"
#include "server/upload_order.h"
#include "server/upload_session.h"
#include "worker/cache/operator_cache.h"
#include "worker/pool/job_queue.h"
#include "worker/pool/worker_pool.h"
#include "worker/tasks/task.h"
#include "worker/tasks/task_runner_options.h"

namespace meshattn::tasks {
class ModelRegistry;  // worker/tasks/model_registry.h (LibTorch: kept out of the service headers)
class TaskRunner;     // worker/tasks/task_runner.h
}  // namespace meshattn::tasks

namespace meshattn::cluster {
class PostgresPool;
class VolumeBlobStore;
class SharedMeshIndex;
class SharedOperatorIndex;
class SharedJobQueue;
class ClusterRunner;
}  // namespace meshattn::cluster

namespace meshattn::server {

class SharedJobTable;  // server/shared_job_table.h

// The distributed mode: the deployment's state in PostgreSQL (meshes, jobs and their queue),
// blobs (mesh bytes, results) and the operator cache on a shared volume. Empty `database`: the
// embedded mode, everything in this process and under data_directory.
struct ClusterOptions {
  std::string database;         // libpq connection string
  std::string blob_directory;   // the shared volume (blobs/ and operators/ below it)
  bool front_end_only = false;  // no workers in this process (meshattn-worker processes run the jobs)
  int max_attempts = 3;         // claims of a job before it ends FAILED (its runners kept dying)
  double lease_seconds = 10;    // a runner's claim lives this long without a heartbeat
  double poll_seconds = 0.25;   // changes arrive by LISTEN/NOTIFY; this bounds the delay if one is lost
  // The finished jobs' results together (database rows and result blobs); past it the oldest
  // jobs are deleted with their blobs. 0: no budget.
  int64_t result_budget_bytes = int64_t{4} << 30;
};

struct InferenceServiceOptions {
  std::string data_directory = "var/meshattn";     // meshes/ and operators/ below it
  int workers = 1;                                 // worker threads
  int thread_budget = 0;                           // threads for all workers; 0: the cores
  int64_t queue_capacity = 64;                     // queued jobs before RESOURCE_EXHAUSTED
  int64_t job_retention = 1000;                    // finished jobs kept for GetJob / ListJobs
  int64_t result_memory_bytes = int64_t{1} << 30;  // result arrays kept for WatchJob (oldest released first)
  double retry_delay_seconds = 1.0;                // suggested to clients refused for a full queue
  UploadLimits upload;
  UploadBudgetOptions upload_budget;              // uploads open at once and the bytes they buffer together
  int64_t cache_memory_bytes = int64_t{2} << 30;  // operator LRU
  int64_t cache_disk_bytes = int64_t{10} << 30;   // on-disk operator store, least recently used evicted (0: no limit)
  int64_t mesh_memory_bytes = int64_t{1} << 30;   // parsed meshes kept in memory
  int64_t mesh_store_bytes = int64_t{10} << 30;   // stored meshes on disk; past it uploads are refused (0: no limit)
  tasks::TaskRunnerOptions runner;
  ClusterOptions cluster;
};

// A task request as parsed from protobuf: mesh ids in the MeshRefs, meshes not yet resolved.
struct Submission {
  tasks::TaskSpec spec;
  int priority = 0;                                 // 0..9, higher first
  std::optional<pool::Clock::time_point> deadline;  // none: no deadline
};

class InferenceService {
 public:
  static absl::StatusOr<std::unique_ptr<InferenceService>> create(InferenceServiceOptions options,
                                                                  std::unique_ptr<tasks::ModelRegistry> models,
                                                                  ServiceMetrics* metrics = nullptr);
  ~InferenceService();  // drains with no grace period

  // Meshes.
  // A new upload holding a ticket of the upload budget; RESOURCE_EXHAUSTED (retry delay) when too
  // many are open.
  absl::StatusOr<UploadSession> newUpload();
  const UploadLimits& uploadLimits() const { return options_.upload; }
  const UploadBudget& uploadBudget() const { return upload_budget_; }
  // Parses (polling `check_point`) and stores the upload.
  absl::StatusOr<MeshStore::PutResult> finishUpload(UploadSession& session,
                                                    const geometry::CheckPoint& check_point = {});
  absl::StatusOr<MeshRecord> mesh(const std::string& id) const { return meshes_->record(id); }
  // The maps of one upload of a mesh (MeshStore::uploadMap).
  absl::StatusOr<std::shared_ptr<const cache::UploadMap>> uploadMap(const std::string& mesh_id,
                                                                    const std::string& upload_id) {
    return meshes_->uploadMap(mesh_id, upload_id);
  }
  // The maps of the uploads a task's request named, for its results in the caller's order
  // (upload_order.h); empty when it named none.
  absl::StatusOr<UploadOrder> uploadOrder(const tasks::TaskSpec& spec);
  // Paged, newest first; the token is the index of the next record. INVALID_ARGUMENT for a bad token.
  absl::StatusOr<std::pair<std::vector<MeshRecord>, std::string>> listMeshes(int page_size,
                                                                             const std::string& token) const;
  absl::Status deleteMesh(const std::string& id);

  // Jobs. submit: NOT_FOUND for an unknown mesh or model, INVALID_ARGUMENT (with the field) for
  // a bad request, RESOURCE_EXHAUSTED (with a retry delay) when the queue is full, UNAVAILABLE
  // while draining.
  absl::StatusOr<pool::JobPtr> submit(Submission submission);
  absl::StatusOr<pool::JobPtr> job(const std::string& id) const;
  absl::StatusOr<pool::JobPtr> cancel(const std::string& id);
  // Newest first, `limit` at most (1..1000; 0: 1000), with the token of the next page ("" on the
  // last); the token is the same kind in both modes. INVALID_ARGUMENT for a bad token.
  absl::StatusOr<std::pair<std::vector<pool::JobPtr>, std::string>> listJobs(int limit,
                                                                             std::optional<pool::JobState> state,
                                                                             const std::string& token = "") const;
  // -1 in the distributed mode (the position is the deployment's, not known here).
  int64_t queuePosition(const pool::Job& job) const { return shared_jobs_ ? -1 : queue_.position(job); }
  bool distributed() const { return shared_jobs_ != nullptr; }

  const tasks::ModelRegistry& models() const { return *models_; }
  cache::OperatorCache& operatorCache() { return *cache_; }
  MeshStore& meshStore() { return *meshes_; }
  int threadsPerWorker() const { return pool_ ? pool_->threadsPerWorker() : 0; }

  // Stops accepting jobs, lets queued and running ones finish for up to `grace`, then cancels the
  // rest and waits up to `cancel_grace` for them to stop at a check point. A job still running
  // then is stuck (a loop without check points): it is abandoned, and drain returns anyway with
  // the count in abandonedJobs() (the process must then exit without destroying the service).
  // Idempotent.
  void drain(std::chrono::milliseconds grace, std::chrono::milliseconds cancel_grace = std::chrono::milliseconds(5000));
  bool draining() const { return draining_.load(); }
  int64_t abandonedJobs() const { return abandoned_.load(); }
  int64_t runningJobs() const { return pool_ ? pool_->running() : 0; }

  // How long the worker or the upload parse that least recently passed a check point has gone
  // without one (zero when nothing runs); the watchdog compares it with its stall time.
  double longestStallSeconds() const;

 private:
  InferenceService(InferenceServiceOptions options, std::unique_ptr<tasks::ModelRegistry> models,
                   ServiceMetrics* metrics);
  // Loads the mesh of `ref` and checks its upload id (if any); errors name `field` / `upload_field`.
  absl::Status resolve(tasks::MeshRef& ref, const char* field, const char* upload_field);
  void remember(const pool::JobPtr& job);
  void recordOutcome(const pool::Job& job, const absl::StatusOr<tasks::TaskResult>& result);
  void enforceResultBudget(int64_t incoming_bytes);
  absl::Status openCluster();
  // The mesh store and the operator cache (on the shared volume in the distributed mode).
  absl::Status openStores();
  // The worker pool over `source` (the local queue, or the shared queue's runner).
  void startPool(pool::JobSource& source);
  absl::StatusOr<pool::JobPtr> submitShared(Submission sub);
  void drainRunner(std::chrono::milliseconds grace, std::chrono::milliseconds cancel_grace);

  InferenceServiceOptions options_;
  UploadBudget upload_budget_;
  std::unique_ptr<tasks::ModelRegistry> models_;
  ServiceMetrics* metrics_;
  // Distributed mode (declared before what uses them, so they are destroyed after).
  std::unique_ptr<cluster::PostgresPool> database_;
  std::unique_ptr<cluster::VolumeBlobStore> blobs_;
  std::unique_ptr<cluster::SharedMeshIndex> mesh_index_;
  std::unique_ptr<cluster::SharedOperatorIndex> operator_index_;
  std::unique_ptr<cluster::SharedJobQueue> shared_queue_;
  std::unique_ptr<SharedJobTable> shared_jobs_;
  std::unique_ptr<cluster::ClusterRunner> cluster_runner_;
  std::unique_ptr<MeshStore> meshes_;
  std::unique_ptr<cache::OperatorCache> cache_;
  std::unique_ptr<tasks::TaskRunner> runner_;
  pool::JobQueue queue_;
  std::unique_ptr<pool::WorkerPool> pool_;

  mutable std::mutex jobs_mutex_;
  std::map<std::string, pool::JobPtr> jobs_;
  std::deque<std::pair<uint64_t, std::string>> job_order_;  // (sequence, id) in submission order, oldest first
  uint64_t job_sequence_ = 0;
  std::atomic<bool> draining_{false};
  std::atomic<int64_t> abandoned_{0};
  mutable std::mutex parses_mutex_;
  std::map<uint64_t, pool::Clock::time_point> parses_;  // upload parses running: last check point
  uint64_t next_parse_ = 0;
  std::mutex drain_mutex_;
  bool drained_ = false;
};

}  // namespace meshattn::server
