#include "worker/pool/job_queue.h"

#include <algorithm>
#include <vector>

#include "absl/strings/str_cat.h"

namespace meshattn::pool {

JobQueue::JobQueue(JobQueueOptions options) : options_(options) {}

absl::Status JobQueue::push(JobPtr job) {
  int64_t depth;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (closed_) return absl::UnavailableError("the server is shutting down and accepts no new work");
    if (int64_t(entries_.size()) >= options_.capacity) {
      return absl::ResourceExhaustedError(
          absl::StrCat("the job queue is full (", options_.capacity, " jobs waiting); retry later"));
    }
    entries_.insert(Entry{job->priority(), sequence_++, std::move(job)});
    depth = int64_t(entries_.size());
  }
  ready_.notify_one();
  if (on_depth) on_depth(depth);
  return absl::OkStatus();
}

JobPtr JobQueue::next() {
  while (true) {
    JobPtr job;
    int64_t depth;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      ready_.wait(lock, [&] { return closed_ || !entries_.empty(); });
      if (entries_.empty()) return nullptr;
      job = entries_.begin()->job;
      entries_.erase(entries_.begin());
      depth = int64_t(entries_.size());
    }
    if (on_depth) on_depth(depth);
    // Dropped before compute: cancelled while queued, or its deadline passed.
    if (job->cancelRequested()) {
      job->finish(absl::CancelledError("cancelled while queued"));
      if (on_dropped) on_dropped(*job);
      continue;
    }
    if (job->deadlinePassed()) {
      job->finish(absl::DeadlineExceededError("the deadline passed while the job was queued"));
      if (on_dropped) on_dropped(*job);
      continue;
    }
    if (on_taken) on_taken(*job, std::chrono::duration<double>(Clock::now() - job->submittedAt()).count());
    return job;
  }
}

void JobQueue::close(bool cancel_queued) {
  std::vector<JobPtr> dropped;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    closed_ = true;
    if (cancel_queued) {
      for (const Entry& e : entries_) dropped.push_back(e.job);
      entries_.clear();
    }
  }
  ready_.notify_all();
  for (const JobPtr& j : dropped) {
    j->finish(absl::CancelledError("the server shut down before the job ran"));
    if (on_dropped) on_dropped(*j);
  }
  if (cancel_queued && on_depth) on_depth(0);
}

bool JobQueue::remove(const Job& job) {
  int64_t depth;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = std::find_if(entries_.begin(), entries_.end(), [&](const Entry& e) { return e.job.get() == &job; });
    if (it == entries_.end()) return false;
    entries_.erase(it);
    depth = int64_t(entries_.size());
  }
  if (on_depth) on_depth(depth);
  return true;
}

int64_t JobQueue::size() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return int64_t(entries_.size());
}

int64_t JobQueue::position(const Job& job) const {
  std::lock_guard<std::mutex> lock(mutex_);
  int64_t i = 0;
  for (const Entry& e : entries_) {
    if (e.job.get() == &job) return i;
    ++i;
  }
  return -1;
}

}  // namespace meshattn::pool
