// WorkerPool: N worker threads that take jobs from a JobSource and run them with an executor.
//
// One thread budget covers the machine: each worker gets threads_per_worker = max(1, budget / N)
// OpenMP threads (LibTorch, OpenBLAS and CHOLMOD all draw on them), so N workers never
// oversubscribe the cores. Workers stop when the source returns nullptr (closed and empty).
#pragma once

#include <atomic>
#include <functional>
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
};

struct WorkerPoolOptions {
  int workers = 1;        // worker threads
  int thread_budget = 0;  // threads for all workers together; 0: the number of cores
};

class WorkerPool {
 public:
  WorkerPool(JobSource& source, JobExecutor& executor, WorkerPoolOptions options = {});
  ~WorkerPool();  // joins (the source must be closed first, or this blocks)

  void join();
  int workers() const { return int(threads_.size()); }
  int threadsPerWorker() const { return threads_per_worker_; }
  int64_t running() const { return running_.load(); }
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
  std::vector<std::thread> threads_;
};

}  // namespace meshattn::pool
