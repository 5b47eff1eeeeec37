// WorkerPool: N worker threads that take jobs from a JobSource and run them with an executor.
//
// One thread budget covers the machine: each worker gets threads_per_worker = max(1, budget / N)
// OpenMP threads (LibTorch, OpenBLAS and CHOLMOD all draw on them), so N workers never
// oversubscribe the cores. Workers stop when the source returns nullptr (closed and empty).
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
  // Called once on each worker thread before its first job.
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
};

class WorkerPool {
 public:
  WorkerPool(JobSource& source, JobExecutor& executor, WorkerPoolOptions options = {});
  ~WorkerPool();  // joins (the source must be closed first, or this blocks)

  void join();
  int workers() const { return int(threads_.size()); }
  int threadsPerWorker() const { return threads_per_worker_; }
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
  std::atomic<int64_t> running_{0};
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
