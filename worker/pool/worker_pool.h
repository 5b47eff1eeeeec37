// WorkerPool: N worker threads that take jobs from a JobSource and run them with an executor.
//
// One thread budget covers the machine, shared by the running jobs: a lone job gets all of it as
// OpenMP threads (LibTorch, OpenBLAS, oneDNN and CHOLMOD all draw on them), k running jobs
// max(1, budget / k) each. A job takes its share when it starts and again at each of its check
// points (applyThreadShare, called by Job::progress), so a long job gives threads back when others
// start and takes them again when they end, and N workers never oversubscribe the cores for longer
// than one check point. Workers stop when the source returns nullptr (closed and empty).
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

#include "absl/status/statusor.h"
#include "worker/pool/job_queue.h"

namespace meshattn::pool {

// What a worker does with a job (the TaskRunner in-process; a remote stub later).
class JobExecutor {
 public:
  virtual ~JobExecutor() = default;
  // Called on the worker thread before each job, with the job's thread share.
  virtual void prepareThread(int threads) = 0;
  virtual absl::StatusOr<tasks::TaskResult> execute(Job& job) = 0;
  // The memory the job is estimated to need while it runs (0: none counted).
  virtual int64_t reservationBytes(const Job&) { return 0; }
};

struct WorkerPoolOptions {
  int workers = 1;        // worker threads
  int thread_budget = 0;  // threads for all workers together; 0: the number of cores
  // Memory all running jobs may reserve together (JobExecutor::reservationBytes); a job that does
  // not fit beside the running ones waits for them (it runs alone when it exceeds the budget, which
  // admission should have refused). 0: no limit.
  int64_t memory_budget_bytes = 0;
  // Memory held outside the jobs' reservations that the budget must leave room for (the threads'
  // retained scratch buffers, geometry::scratchBytesRetained). Empty: none.
  std::function<int64_t()> held_bytes;
  // false: each worker keeps budget / workers threads whatever runs beside it.
  bool share_threads = true;
};

// On a worker thread outside any parallel region and any ScopedOmpThreads: sets the thread's
// OpenMP count to its job's current share if it changed. Elsewhere it does nothing.
void applyThreadShare();

class WorkerPool {
 public:
  WorkerPool(JobSource& source, JobExecutor& executor, WorkerPoolOptions options = {});
  ~WorkerPool();  // joins (the source must be closed first, or this blocks)

  void join();
  int workers() const { return int(threads_.size()); }
  int threadsPerWorker() const { return threads_per_worker_; }
  // The thread share of each running job now (of a job starting now when none runs).
  int threadShare() const { return share_.load(); }
  int64_t running() const { return running_.load(); }
  int64_t reservedBytes() const;
  // How long the running job that least recently passed a check point has gone without one
  // (zero when none runs): a job past the watchdog's stall time is stuck.
  double longestStallSeconds() const;
  // Called when a job starts and ends (metrics, logs).
  std::function<void(const Job&)> on_start;
  // With the outcome, before the job ends (so whatever it records is in place when clients see
  // the job finish); then on_end after.
  std::function<void(const Job&, const absl::StatusOr<tasks::TaskResult>&)> on_result;
  std::function<void(const Job&)> on_end;

 private:
  void loop();

  JobSource& source_;
  JobExecutor& executor_;
  int threads_per_worker_ = 1;
  int thread_budget_ = 1;
  bool share_threads_ = true;
  std::atomic<int64_t> running_{0};
  std::atomic<int> share_{1};
  // Recomputes share_ from running_; under share_mutex_, so the last update reads the latest count.
  void updateShare();
  std::mutex share_mutex_;
  std::function<int64_t()> held_bytes_;
  // Blocks until `bytes` fit the memory budget beside the running jobs' reservations.
  void reserve(int64_t bytes);
  void release(int64_t bytes);

  int64_t memory_budget_ = 0;
  mutable std::mutex current_mutex_;
  std::condition_variable memory_freed_;
  std::vector<JobPtr> current_;  // the jobs running now
  int64_t reserved_ = 0;         // bytes the running jobs reserved
  std::vector<std::thread> threads_;
};

}  // namespace meshattn::pool
