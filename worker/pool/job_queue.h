// JobQueue: the bounded priority queue between admission and the workers.
//
// Higher priority first, FIFO within a priority. `push` never blocks: a full queue is
// RESOURCE_EXHAUSTED (admission control; the caller attaches a retry delay). `next` blocks until a
// job is available or the queue is closed, and finishes (without running) jobs that were
// cancelled or whose deadline passed while they waited. This is the interface a remote worker
// would pull from; the in-process pool is one consumer.
#pragma once

#include <condition_variable>
#include <cstdint>
#include <functional>
#include <mutex>
#include <set>

#include "absl/status/status.h"
#include "worker/pool/job.h"

namespace meshattn::pool {

// Where workers take jobs from (the boundary a remote worker process would sit behind).
class JobSource {
 public:
  virtual ~JobSource() = default;
  // Blocks until a job is ready; nullptr once the source is closed and empty (or drained).
  virtual JobPtr next() = 0;
};

struct JobQueueOptions {
  int64_t capacity = 64;  // queued jobs (not counting running ones)
};

class JobQueue : public JobSource {
 public:
  explicit JobQueue(JobQueueOptions options = {});

  // RESOURCE_EXHAUSTED when full, UNAVAILABLE once closed.
  absl::Status push(JobPtr job);
  JobPtr next() override;

  // Stops accepting. With `cancel_queued`, queued jobs end as cancelled; otherwise workers still
  // drain them. Wakes every waiting worker.
  void close(bool cancel_queued);

  // Takes a queued job out (a cancellation); false if it is not queued.
  bool remove(const Job& job);
  int64_t size() const;
  int64_t capacity() const { return options_.capacity; }
  // 0-based position of a queued job (0: next), -1 if not queued.
  int64_t position(const Job& job) const;
  // Called with (queue depth) after every push and next(); and with the wait of each job taken.
  std::function<void(int64_t depth)> on_depth;
  std::function<void(const Job& job, double wait_seconds)> on_taken;
  // Called for each job the queue ends without running it (cancelled, expired, shut down).
  std::function<void(const Job& job)> on_dropped;

 private:
  struct Entry {
    int priority;
    uint64_t sequence;
    JobPtr job;
    bool operator<(const Entry& o) const {
      return priority != o.priority ? priority > o.priority : sequence < o.sequence;
    }
  };
  JobQueueOptions options_;
  mutable std::mutex mutex_;
  std::condition_variable ready_;
  std::set<Entry> entries_;
  uint64_t sequence_ = 0;
  bool closed_ = false;
};

}  // namespace meshattn::pool
