// SharedJobQueue: the deployment's one job queue and job table, in PostgreSQL.
//
// Front ends submit; runners (meshattn-worker processes, or worker threads of a meshattn-server)
// claim with SELECT ... FOR UPDATE SKIP LOCKED, by priority (higher first), then submission order,
// only jobs whose model they have loaded. A claim is a lease: the runner renews it by heartbeat
// (which also carries progress and returns whether the job was cancelled), and a lease that runs
// out (its runner was killed, partitioned or wedged) is returned to the queue by reapExpired, run
// by every process. A job whose runners keep dying is tried max_attempts times and then ends
// FAILED with a message saying so. Changes notify on commit (notification_listener.h). Deadlines and lease expiry use
// the database's clock, so they mean the same on every machine. Every change increases the row's version (watchers poll
// for it).
//
// States are pool::JobState's names; a finished job keeps its status (code and message) and the
// blob key of its encoded result (worker/tasks/task_codec.h), or a small result itself.
#pragma once

#include <chrono>
#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/statusor.h"
#include "worker/cluster/postgres_pool.h"
#include "worker/pool/job.h"

namespace meshattn::cluster {

// What a job is, serialised completely.
struct SharedJobSpec {
  std::string id;                         // unique; chosen by the front end
  std::string kind;                       // tasks::taskKindName
  std::string spec;                       // tasks::encodeTaskSpec
  std::string model;                      // "name@version" a runner must have loaded; "" any runner
  int priority = 0;                       // 0..9, higher first
  std::optional<double> timeout_seconds;  // from submission, on the database's clock; none: no deadline
  std::string idempotency_key;            // "" none; a second submit with the key returns the first job
  std::string trace_id;
};

struct SharedJobRecord {
  SharedJobSpec spec;
  int64_t sequence = 0;  // submission order
  pool::JobState state = pool::JobState::kQueued;
  std::string stage;
  double fraction = 0;
  int64_t version = 0;
  int attempts = 0;
  std::string lease_owner;
  bool cancel_requested = false;
  absl::Status status;                                       // failed, cancelled, expired
  std::string result_blob;                                   // succeeded: the result's blob, or
  std::string result_inline;                                 // ... the encoded result itself (get, changedSince)
  double submitted_at = 0, started_at = 0, finished_at = 0;  // Unix seconds; 0: not yet
  // Seconds to the deadline on the database's clock when read (negative: passed); none without one.
  std::optional<double> seconds_to_deadline;

  // The deadline on this process's steady clock, taking the record as just read.
  std::optional<pool::Clock::time_point> localDeadline() const {
    if (!seconds_to_deadline) return std::nullopt;
    return pool::Clock::now() +
           std::chrono::duration_cast<pool::Clock::duration>(std::chrono::duration<double>(*seconds_to_deadline));
  }
};

struct SharedJobQueueOptions {
  int64_t capacity = 64;             // queued jobs in the whole deployment before RESOURCE_EXHAUSTED
  double retry_delay_seconds = 1.0;  // suggested to clients refused for a full queue
  int max_attempts = 3;              // claims of one job before it ends FAILED
  double lease_seconds = 10;         // a claim lives this long without a heartbeat
};

class SharedJobQueue {
 public:
  SharedJobQueue(PostgresPool& pool, SharedJobQueueOptions options);

  // RESOURCE_EXHAUSTED (with a retry delay) when the deployment's backlog is at capacity. With an
  // idempotency key already used, returns that job and inserts nothing.
  absl::StatusOr<SharedJobRecord> submit(const SharedJobSpec& spec);

  // The next job for a runner that has loaded `models`; none when nothing is ready. A queued job
  // whose deadline passed is never claimed (reapExpired ends it).
  absl::StatusOr<std::optional<SharedJobRecord>> claim(const std::string& runner,
                                                       const std::vector<std::string>& models);

  struct Heartbeat {
    bool cancel_requested = false;
    bool lease_lost = false;  // the lease ran out and the job went back to the queue or ended
  };
  // Renews the lease and records progress.
  absl::StatusOr<Heartbeat> heartbeat(const std::string& id, const std::string& runner, const std::string& stage,
                                      double fraction);
  // Ends a job the runner holds: OK with the result (its blob's key, or, up to kInlineResultBytes,
  // the encoded result itself in `result_inline`), or the error (CANCELLED -> cancelled,
  // DEADLINE_EXCEEDED -> expired, other -> failed). FAILED_PRECONDITION when the lease was lost
  // (the job is someone else's now; the result is dropped).
  // `result_bytes`: the encoded result's size wherever it is (the deployment's result budget
  // counts it).
  absl::Status finish(const std::string& id, const std::string& runner, const absl::Status& status,
                      const std::string& result_blob, const std::string& result_inline = "", int64_t result_bytes = 0);
  static constexpr size_t kInlineResultBytes = 64 << 10;
  // Hands a held job back to the queue without counting the attempt (a runner shutting down).
  absl::Status release(const std::string& id, const std::string& runner);
  // Ends queued jobs whose deadline passed (expired), and returns expired leases to the queue or
  // ends their jobs FAILED past max_attempts. Returns how
  // many jobs it changed.
  absl::StatusOr<int64_t> reapExpired();

  // NOT_FOUND for an unknown id.
  absl::StatusOr<SharedJobRecord> get(const std::string& id);
  // A queued job ends cancelled at once; a running one is asked to stop (its runner sees it at
  // the next heartbeat). Finished: unchanged.
  absl::StatusOr<SharedJobRecord> cancel(const std::string& id);
  // Newest first; the token is the sequence to continue below ("" first page). INVALID_ARGUMENT for
  // a bad token.
  absl::StatusOr<std::pair<std::vector<SharedJobRecord>, std::string>> list(int page_size, const std::string& token,
                                                                            std::optional<pool::JobState> state);
  // Of the ids given, those whose version is above the one given (a watcher's poll).
  absl::StatusOr<std::vector<SharedJobRecord>> changedSince(const std::vector<std::pair<std::string, int64_t>>& seen);
  // Queued jobs in the deployment.
  absl::StatusOr<int64_t> backlog();
  // Deletes finished jobs beyond the newest `keep`, and the older ones while the newest' results
  // pass `result_budget_bytes` together (0: no budget; the newest finished job always stays);
  // returns the result blobs no remaining job names, for the caller to remove.
  absl::StatusOr<std::vector<std::string>> pruneFinished(int64_t keep, int64_t result_budget_bytes = 0);
  // Bytes of the finished jobs' results together (what the budget is held to).
  absl::StatusOr<int64_t> finishedResultBytes();

  const SharedJobQueueOptions& options() const { return options_; }
  PostgresPool& database() { return pool_; }

 private:
  PostgresPool& pool_;
  SharedJobQueueOptions options_;
};

pool::JobState parseJobState(const std::string& name);

}  // namespace meshattn::cluster
