#include "worker/pool/worker_pool.h"

#include <omp.h>

#include <algorithm>
#include <exception>

#include "worker/geometry/geometry_error.h"
#include "worker/geometry/scoped_omp_threads.h"

namespace meshattn::pool {
namespace {

// The share of the job the calling worker thread runs; null on other threads.
thread_local const std::atomic<int>* tls_share = nullptr;

}  // namespace

void applyThreadShare() {
  if (tls_share == nullptr || omp_in_parallel() || geometry::ScopedOmpThreads::active()) return;
  const int want = tls_share->load(std::memory_order_relaxed);
  if (want != omp_get_max_threads()) omp_set_num_threads(want);
}

WorkerPool::WorkerPool(JobSource& source, JobExecutor& executor, WorkerPoolOptions options)
    : source_(source),
      executor_(executor),
      held_bytes_(std::move(options.held_bytes)),
      memory_budget_(options.memory_budget_bytes) {
  const int n = std::max(1, options.workers);
  thread_budget_ =
      options.thread_budget > 0 ? options.thread_budget : int(std::max(1u, std::thread::hardware_concurrency()));
  threads_per_worker_ = std::max(1, thread_budget_ / n);
  share_threads_ = options.share_threads;
  updateShare();
  for (int i = 0; i < n; ++i) threads_.emplace_back([this] { loop(); });
}

void WorkerPool::updateShare() {
  std::lock_guard<std::mutex> lock(share_mutex_);
  const int64_t running = std::max<int64_t>(1, running_.load());
  share_ = share_threads_ ? int(std::max<int64_t>(1, thread_budget_ / running)) : threads_per_worker_;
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
  // What the threads keep between calls is not the jobs' to reserve; it only grows while jobs run,
  // so it is read each time the waiters are woken.
  memory_freed_.wait(lock, [&] {
    const int64_t held = held_bytes_ ? held_bytes_() : 0;
    return reserved_ == 0 || reserved_ + bytes + held <= memory_budget_;
  });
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
  tls_share = &share_;
  while (JobPtr job = source_.next()) {
    const int64_t reservation = memory_budget_ > 0 ? executor_.reservationBytes(*job) : 0;
    reserve(reservation);
    ++running_;
    updateShare();
    executor_.prepareThread(share_.load());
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
    updateShare();
    if (on_end) on_end(*job);
  }
}

}  // namespace meshattn::pool
