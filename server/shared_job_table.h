// SharedJobTable: a front end's view of the deployment's jobs (distributed mode).
//
// Jobs live in the shared queue (worker/cluster/shared_job_queue.h); this table keeps a local
// pool::Job per job a client asked about, a mirror the gRPC layer watches exactly like a job of
// the embedded pool. A poller reads the rows of unfinished mirrors whose version changed whenever a job
// row changes anywhere (LISTEN/NOTIFY; at least every `poll_seconds`), and replays the change on the
// mirror: running, progress, and the end with the result read from the blob store. Any front end
// can mirror any job, so GetJob, WatchJob, CancelJob and ListJobs answer everywhere.
#pragma once

#include <atomic>
#include <condition_variable>
#include <deque>
#include <functional>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "absl/status/statusor.h"
#include "worker/cluster/blob_store.h"
#include "worker/cluster/notification_listener.h"
#include "worker/cluster/shared_job_queue.h"
#include "worker/pool/job.h"

namespace meshattn::server {

struct SharedJobTableOptions {
  // A committed change reaches the mirrors at once (LISTEN/NOTIFY); this bounds the delay when a
  // notification is lost (a reconnect).
  double poll_seconds = 0.25;
  int64_t mirrors = 1000;  // finished mirrors kept in memory (a forgotten one is read again on request)
  // Result bytes the finished mirrors keep together; past it the oldest are forgotten.
  int64_t result_memory_bytes = int64_t{1} << 30;
  // Finished jobs kept in the database; every `prune_seconds` the older ones are deleted, with
  // the result blobs no other job names (any front end may do it).
  int64_t job_retention = 1000;
  // Result bytes the finished jobs in the database keep together (blobs and inline); past it the
  // oldest jobs are deleted with their blobs at the next prune. 0: no budget.
  int64_t result_budget_bytes = int64_t{4} << 30;
  double prune_seconds = 10;
};

class SharedJobTable {
 public:
  SharedJobTable(cluster::SharedJobQueue& queue, cluster::BlobStore& blobs, SharedJobTableOptions options = {});
  ~SharedJobTable();

  // Enqueues `spec` (meshes resolved, its model pinned) in the shared queue and returns its mirror;
  // `shared` carries the deadline (timeout_seconds, on the database's clock).
  absl::StatusOr<pool::JobPtr> submit(tasks::TaskSpec spec, const cluster::SharedJobSpec& shared);
  // NOT_FOUND (field job_id) for an id the deployment does not know.
  absl::StatusOr<pool::JobPtr> job(const std::string& id);
  absl::StatusOr<pool::JobPtr> cancel(const std::string& id);
  // Newest first.
  // Newest first, with the token of the next page (SharedJobQueue::list).
  absl::StatusOr<std::pair<std::vector<pool::JobPtr>, std::string>> jobs(int limit, std::optional<pool::JobState> state,
                                                                         const std::string& token);

  // Metrics: `finished` once per mirror when it ends; `backlog` about once a second with the
  // deployment's queued jobs (the gauge an autoscaler reads).
  using Finished = std::function<void(const pool::Job&, const absl::StatusOr<tasks::TaskResult>&)>;
  void setCallbacks(Finished finished, std::function<void(int64_t queued)> backlog);

 private:
  struct Mirror {
    pool::JobPtr job;
    int64_t version = 0;
    int64_t result_bytes = 0;  // the arrays of its result, once finished
  };
  // Forgets the oldest finished mirrors while their results pass the budget.
  void enforceResultBudgetLocked();
  void prune();
  // The mirror of a row, created (and brought up to date) if needed.
  pool::JobPtr mirror(const cluster::SharedJobRecord& record, std::optional<tasks::TaskSpec> spec);
  void apply(pool::Job& job, const cluster::SharedJobRecord& record);
  void pollLoop();

  cluster::SharedJobQueue& queue_;
  cluster::BlobStore& blobs_;
  SharedJobTableOptions options_;
  std::mutex mutex_;
  std::condition_variable wake_;
  std::map<std::string, Mirror> mirrors_;
  std::deque<std::string> order_;  // mirrors, oldest first
  int64_t result_bytes_ = 0;       // held by the mirrors' results
  bool stopping_ = false;
  Finished on_finished_;                     // guarded by mutex_
  std::function<void(int64_t)> on_backlog_;  // guarded by mutex_
  cluster::NotificationListener listener_;
  std::thread poller_;
};

}  // namespace meshattn::server
