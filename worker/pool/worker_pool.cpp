#include "worker/pool/worker_pool.h"

#include <exception>

namespace meshattn::pool {

WorkerPool::WorkerPool(JobSource& source, JobExecutor& executor, WorkerPoolOptions options)
    : source_(source), executor_(executor) {
  const int n = std::max(1, options.workers);
  const int budget =
      options.thread_budget > 0 ? options.thread_budget : int(std::max(1u, std::thread::hardware_concurrency()));
  threads_per_worker_ = std::max(1, budget / n);
  for (int i = 0; i < n; ++i) threads_.emplace_back([this] { loop(); });
}

WorkerPool::~WorkerPool() { join(); }

void WorkerPool::join() {
  for (std::thread& t : threads_) {
    if (t.joinable()) t.join();
  }
}

void WorkerPool::loop() {
  executor_.prepareThread(threads_per_worker_);
  while (JobPtr job = source_.next()) {
    ++running_;
    job->markRunning();
    if (on_start) on_start(*job);
    absl::StatusOr<tasks::TaskResult> result = absl::InternalError("the executor did not run");
    try {
      result = executor_.execute(*job);
    } catch (const std::exception& e) {
      result = absl::InternalError(e.what());
    }
    if (on_result) on_result(*job, result);
    job->finish(std::move(result));
    --running_;
    if (on_end) on_end(*job);
  }
}

}  // namespace meshattn::pool
