#include "worker/pool/job_queue.h"

#include <gtest/gtest.h>
#include <omp.h>

#include <atomic>
#include <chrono>
#include <thread>

#include "worker/geometry/geometry_error.h"
#include "worker/geometry/scoped_omp_threads.h"
#include "worker/pool/worker_pool.h"

namespace meshattn::pool {
namespace {

WorkerPoolOptions poolOptions(int workers, int thread_budget) {
  WorkerPoolOptions o;
  o.workers = workers;
  o.thread_budget = thread_budget;
  return o;
}

JobPtr job(const std::string& id, int priority, std::optional<Clock::time_point> deadline = std::nullopt) {
  return std::make_shared<Job>(id, tasks::ComputeOperatorsTask{}, priority, deadline);
}

TEST(JobQueue, HigherPriorityFirstThenFifo) {
  JobQueue q(JobQueueOptions{10});
  ASSERT_TRUE(q.push(job("a", 0)).ok());
  ASSERT_TRUE(q.push(job("b", 5)).ok());
  ASSERT_TRUE(q.push(job("c", 0)).ok());
  ASSERT_TRUE(q.push(job("d", 5)).ok());
  std::string order;
  for (int i = 0; i < 4; ++i) order += q.next()->id();
  EXPECT_EQ(order, "bdac");
}

TEST(JobQueue, FullIsResourceExhaustedAndClosedIsUnavailable) {
  JobQueue q(JobQueueOptions{2});
  ASSERT_TRUE(q.push(job("a", 0)).ok());
  ASSERT_TRUE(q.push(job("b", 0)).ok());
  EXPECT_EQ(q.push(job("c", 0)).code(), absl::StatusCode::kResourceExhausted);
  EXPECT_EQ(q.size(), 2);
  q.close(/*cancel_queued=*/false);
  EXPECT_EQ(q.push(job("d", 0)).code(), absl::StatusCode::kUnavailable);
  EXPECT_EQ(q.next()->id(), "a");  // closed queues still drain
  EXPECT_EQ(q.next()->id(), "b");
  EXPECT_EQ(q.next(), nullptr);
}

TEST(JobQueue, CancelledAndExpiredJobsAreDroppedBeforeCompute) {
  JobQueue q;
  JobPtr cancelled = job("cancelled", 0);
  JobPtr expired = job("expired", 0, Clock::now() - std::chrono::seconds(1));
  JobPtr live = job("live", 0);
  for (const JobPtr& j : {cancelled, expired, live}) ASSERT_TRUE(q.push(j).ok());
  EXPECT_EQ(q.position(*live), 2);
  cancelled->cancel();
  std::vector<std::string> dropped;
  q.on_dropped = [&](const Job& j) { dropped.push_back(j.id()); };
  EXPECT_EQ(q.next()->id(), "live");
  EXPECT_EQ(dropped, (std::vector<std::string>{"cancelled", "expired"}));
  EXPECT_EQ(cancelled->snapshot().state, JobState::kCancelled);
  EXPECT_EQ(expired->snapshot().state, JobState::kExpired);
  EXPECT_EQ(expired->snapshot().status.code(), absl::StatusCode::kDeadlineExceeded);
}

TEST(JobQueue, CloseWithCancelEndsQueuedJobs) {
  JobQueue q;
  JobPtr a = job("a", 0);
  ASSERT_TRUE(q.push(a).ok());
  q.close(/*cancel_queued=*/true);
  EXPECT_EQ(a->snapshot().state, JobState::kCancelled);
  EXPECT_EQ(q.next(), nullptr);
}

TEST(Job, StatesAndListeners) {
  JobPtr j = job("j", 0);
  int calls = 0;
  const uint64_t token = j->subscribe([&] { ++calls; });
  j->markRunning();
  j->setProgress("eigenpairs", 0.5);
  EXPECT_EQ(j->snapshot().stage, "eigenpairs");
  j->finish(tasks::TaskResult{});
  EXPECT_EQ(j->snapshot().state, JobState::kSucceeded);
  EXPECT_FALSE(j->cancel());               // already over
  j->finish(absl::InternalError("late"));  // only the first finish counts
  EXPECT_EQ(j->snapshot().state, JobState::kSucceeded);
  EXPECT_EQ(calls, 3);
  j->unsubscribe(token);
  j->setProgress("x", 1);
  EXPECT_EQ(calls, 3);
}

TEST(Job, ProgressStopsAtTheDeadline) {
  JobPtr j = job("j", 0, Clock::now() + std::chrono::milliseconds(30));
  geometry::Progress p = j->progress();
  EXPECT_NO_THROW(p.check("stage", 0.1));
  std::this_thread::sleep_for(std::chrono::milliseconds(40));
  EXPECT_THROW(p.check("stage", 0.2), geometry::GeometryError);
  j->finish(absl::CancelledError("stopped"));
  EXPECT_EQ(j->snapshot().state, JobState::kExpired);
}

class CountingExecutor : public JobExecutor {
 public:
  void prepareThread(int threads) override { threads_seen = threads; }
  absl::StatusOr<tasks::TaskResult> execute(Job& job) override {
    ++executed;
    if (job.id() == "fail") return absl::InvalidArgumentError("bad");
    return tasks::TaskResult{};
  }
  std::atomic<int> executed{0};
  std::atomic<int> threads_seen{0};
};

TEST(WorkerPool, RunsEveryJobWithinTheThreadBudget) {
  JobQueue q;
  CountingExecutor e;
  std::vector<JobPtr> jobs;
  for (int i = 0; i < 20; ++i) jobs.push_back(job(i == 7 ? "fail" : std::to_string(i), 0));
  {
    WorkerPoolOptions o = poolOptions(2, 4);
    o.share_threads = false;  // fixed: budget / workers
    WorkerPool pool(q, e, o);
    EXPECT_EQ(pool.threadsPerWorker(), 2);
    for (const JobPtr& j : jobs) ASSERT_TRUE(q.push(j).ok());
    q.close(false);
    pool.join();
  }
  EXPECT_EQ(e.executed.load(), 20);
  EXPECT_EQ(e.threads_seen.load(), 2);
  for (const JobPtr& j : jobs) {
    EXPECT_EQ(j->snapshot().state, j->id() == "fail" ? JobState::kFailed : JobState::kSucceeded);
  }
}

// A lone job gets the whole budget; when a second starts each has half, the first from its next
// check point on; when the second ends the first takes the whole budget back at its next one.
TEST(WorkerPool, ALoneJobUsesTheWholeThreadBudgetAndSharesItWhenOthersStart) {
  class Phased : public JobExecutor {
   public:
    void prepareThread(int threads) override { omp_set_num_threads(threads); }
    absl::StatusOr<tasks::TaskResult> execute(Job& job) override {
      const geometry::Progress p = job.progress();
      if (job.id() == "second") {
        second_started_with = omp_get_max_threads();
        second_running = true;
        waitFor(release_second);
        return tasks::TaskResult{};
      }
      first_started_with = omp_get_max_threads();
      first_started = true;
      waitFor(second_running);
      p.check("beside the second", 0.5);
      first_beside_second = omp_get_max_threads();
      release_second = true;
      waitFor(second_done);
      p.check("alone again", 0.9);
      first_alone_again = omp_get_max_threads();
      return tasks::TaskResult{};
    }
    // Bounded: a failed expectation ends the test instead of hanging it.
    static void waitFor(const std::atomic<bool>& flag) {
      for (int i = 0; i < 2000 && !flag; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    std::atomic<int> first_started_with{0}, first_beside_second{0}, first_alone_again{0}, second_started_with{0};
    std::atomic<bool> first_started{false}, second_running{false}, release_second{false}, second_done{false};
  } e;
  JobQueue q;
  WorkerPool pool(q, e, poolOptions(2, 4));
  EXPECT_EQ(pool.threadShare(), 4);
  JobPtr first = job("first", 0), second = job("second", 0);
  ASSERT_TRUE(q.push(first).ok());
  Phased::waitFor(e.first_started);
  ASSERT_TRUE(q.push(second).ok());
  for (int i = 0; i < 2000 && second->snapshot().state != JobState::kSucceeded; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  EXPECT_EQ(second->snapshot().state, JobState::kSucceeded);
  for (int i = 0; i < 2000 && pool.threadShare() != 4; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  e.second_done = true;
  q.close(false);
  pool.join();
  EXPECT_EQ(e.first_started_with.load(), 4);
  EXPECT_EQ(e.second_started_with.load(), 2);
  EXPECT_EQ(e.first_beside_second.load(), 2);
  EXPECT_EQ(e.first_alone_again.load(), 4);
  EXPECT_EQ(first->snapshot().state, JobState::kSucceeded);
}

// A check point inside a ScopedOmpThreads (a step pinned to fewer threads) leaves the count alone.
TEST(WorkerPool, ACheckPointKeepsAScopedThreadCount) {
  class Scoped : public JobExecutor {
   public:
    void prepareThread(int threads) override { omp_set_num_threads(threads); }
    absl::StatusOr<tasks::TaskResult> execute(Job& job) override {
      const geometry::Progress p = job.progress();
      {
        const geometry::ScopedOmpThreads one(1);
        p.check("pinned", 0.5);
        inside = omp_get_max_threads();
      }
      after = omp_get_max_threads();
      return tasks::TaskResult{};
    }
    std::atomic<int> inside{0}, after{0};
  } e;
  JobQueue q;
  WorkerPool pool(q, e, poolOptions(1, 3));
  ASSERT_TRUE(q.push(job("a", 0)).ok());
  q.close(false);
  pool.join();
  EXPECT_EQ(e.inside.load(), 1);
  EXPECT_EQ(e.after.load(), 3);
}

// Jobs that each reserve 60 of a budget of 100: never two at once, though two workers are free.
class ReservingExecutor : public JobExecutor {
 public:
  explicit ReservingExecutor(int64_t bytes = 60) : bytes_(bytes) {}
  void prepareThread(int) override {}
  int64_t reservationBytes(const Job&) override { return bytes_; }
  absl::StatusOr<tasks::TaskResult> execute(Job&) override {
    const int now = ++concurrent;
    int seen = most.load();
    while (now > seen && !most.compare_exchange_weak(seen, now)) {
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    --concurrent;
    return tasks::TaskResult{};
  }
  std::atomic<int> concurrent{0};
  std::atomic<int> most{0};

 private:
  int64_t bytes_;
};

TEST(WorkerPool, JobsWaitForTheMemoryTheRunningOnesReserved) {
  JobQueue q;
  ReservingExecutor e;
  WorkerPoolOptions o = poolOptions(2, 2);
  o.memory_budget_bytes = 100;
  {
    WorkerPool pool(q, e, o);
    for (int i = 0; i < 6; ++i) ASSERT_TRUE(q.push(job(std::to_string(i), 0)).ok());
    q.close(false);
    pool.join();
    EXPECT_EQ(pool.reservedBytes(), 0);
  }
  EXPECT_EQ(e.most.load(), 1);
  o.memory_budget_bytes = 120;  // two fit
  JobQueue q2;
  ReservingExecutor e2;
  {
    WorkerPool pool(q2, e2, o);
    for (int i = 0; i < 6; ++i) ASSERT_TRUE(q2.push(job(std::to_string(i), 0)).ok());
    q2.close(false);
    pool.join();
  }
  EXPECT_EQ(e2.most.load(), 2);
}

// Memory the threads hold outside the reservations (retained scratch) counts against the budget:
// two jobs of 40 with 30 held do not fit a budget of 100 together.
TEST(WorkerPool, HeldBytesCountAgainstTheMemoryBudget) {
  for (const int64_t held : {int64_t{0}, int64_t{30}}) {
    ReservingExecutor e(40);
    JobQueue q;
    WorkerPoolOptions o = poolOptions(2, 2);
    o.memory_budget_bytes = 100;
    o.held_bytes = [held] { return held; };
    {
      WorkerPool pool(q, e, o);
      for (int i = 0; i < 6; ++i) ASSERT_TRUE(q.push(job(std::to_string(i), 0)).ok());
      q.close(false);
      pool.join();
    }
    EXPECT_EQ(e.most.load(), held == 0 ? 2 : 1) << held;
  }
}

TEST(WorkerPool, ALongestStallIsTheTimeSinceARunningJobsLastCheckPoint) {
  JobQueue q;
  class Sleeper : public JobExecutor {
   public:
    void prepareThread(int) override {}
    absl::StatusOr<tasks::TaskResult> execute(Job& job) override {
      job.progress().check("a", 0.0);
      started = true;
      while (!release) std::this_thread::sleep_for(std::chrono::milliseconds(5));  // no check points
      return tasks::TaskResult{};
    }
    std::atomic<bool> started{false}, release{false};
  } e;
  WorkerPool pool(q, e, poolOptions(1, 1));
  EXPECT_EQ(pool.longestStallSeconds(), 0.0);
  ASSERT_TRUE(q.push(job("stuck", 0)).ok());
  while (!e.started) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  EXPECT_GE(pool.longestStallSeconds(), 0.2);
  e.release = true;
  q.close(false);
  pool.join();
  EXPECT_EQ(pool.longestStallSeconds(), 0.0);
}

}  // namespace
}  // namespace meshattn::pool
