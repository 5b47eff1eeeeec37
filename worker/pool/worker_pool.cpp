#include "worker/pool/worker_pool.h"

#include <algorithm>
#include <exception>

#include "worker/geometry/geometry_error.h"

namespace meshattn::pool {

WorkerPool::WorkerPool(JobSource& source, JobExecutor& executor, WorkerPoolOptions options)
    : source_(source), executor_(executor), memory_budget_(options.memory_budget_bytes) {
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

void WorkerPool::reserve(int64_t bytes) {
  if (bytes <= 0) return;
  std::unique_lock<std::mutex> lock(current_mutex_);
  memory_freed_.wait(lock, [&] { return reserved_ == 0 || reserved_ + bytes <= memory_budget_; });
  reserved_ += bytes;
}

void WorkerPool::release(int64_t bytes) {
  if (bytes <= 0) return;
  {
    std::lock_guard<std::mutex> lock(current_mutex_);
    reserved_ -= bytes;
  }
  memory_freed_.notify_all();
}

int64_t WorkerPool::reservedBytes() const {
  std::lock_guard<std::mutex> lock(current_mutex_);
  return reserved_;
}

double WorkerPool::longestStallSeconds() const {
  const Clock::time_point now = Clock::now();
  double longest = 0.0;
  std::lock_guard<std::mutex> lock(current_mutex_);
  for (const JobPtr& job : current_) {
    longest = std::max(longest, std::chrono::duration<double>(now - job->lastHeartbeat()).count());
  }
  return longest;
}

void WorkerPool::loop() {
  executor_.prepareThread(threads_per_worker_);
  while (JobPtr job = source_.next()) {
    const int64_t reservation = memory_budget_ > 0 ? executor_.reservationBytes(*job) : 0;
    reserve(reservation);
    ++running_;
    job->markRunning();
    {
      std::lock_guard<std::mutex> lock(current_mutex_);
      current_.push_back(job);
    }
    if (on_start) on_start(*job);
    absl::StatusOr<tasks::TaskResult> result = absl::InternalError("the executor did not run");
    try {
      result = executor_.execute(*job);
    } catch (...) {
      result = geometry::currentExceptionToStatus();  // nothing may escape a worker thread
    }
    if (on_result) on_result(*job, result);
    job->finish(std::move(result));
    {
      std::lock_guard<std::mutex> lock(current_mutex_);
      current_.erase(std::find(current_.begin(), current_.end(), job));
    }
    release(reservation);
    --running_;
    if (on_end) on_end(*job);
  }
}

}  // namespace meshattn::pool
