// The front ends' view of the deployment's jobs (server/shared_job_table.h) against a real
// PostgreSQL: one front end sees another's job to its end, old jobs are pruned with the blobs no
// job names, and results stay within the memory budget (a forgotten mirror is read again).
#include "server/shared_job_table.h"

#include <gtest/gtest.h>

#include <chrono>
#include <functional>
#include <thread>

#include "tests/postgres_fixture.h"
#include "tests/scratch_directory.h"
#include "worker/tasks/task_codec.h"

namespace meshattn::server {
namespace {

using pool::JobState;

class SharedJobTableTest : public testing::PostgresTest {
 protected:
  void SetUp() override {
    PostgresTest::SetUp();
    emptyTable("meshattn_jobs");
    queue_ = std::make_unique<cluster::SharedJobQueue>(*pool_, cluster::SharedJobQueueOptions{});
    blobs_ = *cluster::VolumeBlobStore::open({testing::scratchDirectory("blobs"), 0});
  }

  // A submission as a front end makes it (a spec naming a mesh by id).
  static cluster::SharedJobSpec sharedSpec(const std::string& id) {
    cluster::SharedJobSpec s;
    s.id = id;
    s.kind = "compute_operators";
    s.spec = tasks::encodeTaskSpec(tasks::ComputeOperatorsTask{{std::string(64, 'a'), nullptr}, {}, false});
    return s;
  }
  static tasks::TaskResult result(int values) {
    tasks::TaskResult r;
    r.arrays.push_back({"hks", values, 1, std::vector<float>(size_t(values), 0.5f), {}});
    r.mesh_id = std::string(64, 'a');
    return r;
  }
  // Runs a job as a worker would: claim, progress, finish with `r` (inline or as a blob).
  void runJob(const std::string& id, const tasks::TaskResult& r, bool as_blob = false) {
    auto claimed = queue_->claim("runner", {});
    ASSERT_TRUE(claimed.ok() && claimed->has_value());
    ASSERT_EQ((*claimed)->spec.id, id);
    ASSERT_TRUE(queue_->heartbeat(id, "runner", "eigenpairs", 0.5).ok());
    const std::string bytes = tasks::encodeTaskResult(r);
    if (as_blob) {
      ASSERT_TRUE(queue_
                      ->finish(id, "runner", absl::OkStatus(), *blobs_->put("result", bytes), "",
                               static_cast<int64_t>(bytes.size()))
                      .ok());
    } else {
      ASSERT_TRUE(queue_->finish(id, "runner", absl::OkStatus(), "", bytes).ok());
    }
  }
  // Submits j0 .. j{count - 1} through `table` and runs each with result_of(i) as a blob; returns
  // their blob keys (fewer when one failed, with the failure recorded).
  std::vector<std::string> submitAndRun(SharedJobTable& table, int count,
                                        const std::function<tasks::TaskResult(int)>& result_of) {
    std::vector<std::string> keys;
    for (int i = 0; i < count; ++i) {
      const std::string id = "j" + std::to_string(i);
      EXPECT_TRUE(table.submit(*tasks::decodeTaskSpec(sharedSpec(id).spec), sharedSpec(id)).ok());
      runJob(id, result_of(i), /*as_blob=*/true);
      auto r = queue_->get(id);
      EXPECT_TRUE(r.ok()) << r.status();
      if (!r.ok()) return keys;
      keys.push_back(r->result_blob);
    }
    return keys;
  }
  static bool waitFor(const pool::JobPtr& job, JobState state, double seconds = 5) {
    const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
    while (std::chrono::steady_clock::now() < until) {
      if (job->snapshot().state == state) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    return false;
  }

  std::unique_ptr<cluster::SharedJobQueue> queue_;
  std::unique_ptr<cluster::VolumeBlobStore> blobs_;
};

TEST_F(SharedJobTableTest, AnotherFrontEndFollowsAJobToItsResult) {
  SharedJobTable a(*queue_, *blobs_), b(*queue_, *blobs_);
  auto submitted = a.submit(*tasks::decodeTaskSpec(sharedSpec("j1").spec), sharedSpec("j1"));
  ASSERT_TRUE(submitted.ok()) << submitted.status();
  auto seen = b.job("j1");
  ASSERT_TRUE(seen.ok());
  EXPECT_EQ((*seen)->snapshot().state, JobState::kQueued);
  EXPECT_STREQ(tasks::taskKindName((*seen)->spec()), "compute_operators");
  runJob("j1", result(1000));
  ASSERT_TRUE(waitFor(*seen, JobState::kSucceeded));
  ASSERT_TRUE(waitFor(*submitted, JobState::kSucceeded));
  const pool::JobSnapshot s = (*seen)->snapshot();
  ASSERT_TRUE(s.result);
  EXPECT_EQ(s.result->arrays[0].values, std::vector<float>(1000, 0.5f));
  EXPECT_GE(s.finished_at, s.started_at);  // the database's times, not the mirror's
  EXPECT_TRUE(absl::IsNotFound(b.job("nope").status()));
}

TEST_F(SharedJobTableTest, CancellationFromAnotherFrontEnd) {
  SharedJobTable a(*queue_, *blobs_), b(*queue_, *blobs_);
  auto job = a.submit(*tasks::decodeTaskSpec(sharedSpec("j1").spec), sharedSpec("j1"));
  ASSERT_TRUE(job.ok());
  ASSERT_TRUE(b.cancel("j1").ok());
  EXPECT_TRUE(waitFor(*job, JobState::kCancelled));
}

TEST_F(SharedJobTableTest, OldJobsArePrunedWithTheBlobsNoJobNames) {
  SharedJobTableOptions o;
  o.job_retention = 1;
  o.prune_seconds = 0.05;
  SharedJobTable table(*queue_, *blobs_, o);
  const std::vector<std::string> keys = submitAndRun(table, 3, [](int i) { return result(20000 + i); });
  ASSERT_EQ(keys.size(), 3u);
  // A prune deletes the rows, then the blobs they named: wait for both.
  const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(20);
  while ((queue_->get("j1").ok() || blobs_->get(keys[1]).ok()) && std::chrono::steady_clock::now() < until) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  EXPECT_TRUE(absl::IsNotFound(queue_->get("j0").status()));
  EXPECT_TRUE(absl::IsNotFound(queue_->get("j1").status()));
  EXPECT_TRUE(queue_->get("j2").ok());
  EXPECT_TRUE(absl::IsNotFound(blobs_->get(keys[0]).status()));
  EXPECT_TRUE(absl::IsNotFound(blobs_->get(keys[1]).status()));
  EXPECT_TRUE(blobs_->get(keys[2]).ok());
}

// The deployment's result budget: three results of about 80 kB against a budget of two and a
// half: the oldest job goes though the retention would keep it; their one blob (the same bytes)
// stays while newer jobs name it.
TEST_F(SharedJobTableTest, FinishedResultsAreHeldToTheirByteBudget) {
  const int64_t one = static_cast<int64_t>(tasks::encodeTaskResult(result(20000)).size());
  SharedJobTableOptions o;
  o.job_retention = 100;
  o.result_budget_bytes = 2 * one + one / 2;
  o.prune_seconds = 0.05;
  SharedJobTable table(*queue_, *blobs_, o);
  const std::vector<std::string> keys = submitAndRun(table, 3, [](int) { return result(20000); });
  ASSERT_EQ(keys.size(), 3u);
  const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(20);
  while (queue_->get("j0").ok() && std::chrono::steady_clock::now() < until) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  EXPECT_TRUE(absl::IsNotFound(queue_->get("j0").status()));
  EXPECT_TRUE(queue_->get("j1").ok());
  EXPECT_TRUE(queue_->get("j2").ok());
  EXPECT_LE(*queue_->finishedResultBytes(), o.result_budget_bytes);
  // The three results are the same bytes, one blob: it stays while j1 and j2 name it.
  EXPECT_TRUE(blobs_->get(keys[2]).ok());
}

TEST_F(SharedJobTableTest, ResultsStayWithinTheBudgetAndAForgottenMirrorIsReadAgain) {
  SharedJobTableOptions o;
  o.result_memory_bytes = 6000;  // one result of 1,000 floats (4,000 bytes), not two
  SharedJobTable table(*queue_, *blobs_, o);
  std::vector<pool::JobPtr> jobs;
  for (int i = 0; i < 3; ++i) {
    const std::string id = "j" + std::to_string(i);
    auto job = table.submit(*tasks::decodeTaskSpec(sharedSpec(id).spec), sharedSpec(id));
    ASSERT_TRUE(job.ok());
    runJob(id, result(1000));
    ASSERT_TRUE(waitFor(*job, JobState::kSucceeded));
    jobs.push_back(*job);
  }
  auto newest = table.job("j2");  // the newest result is kept
  ASSERT_TRUE(newest.ok());
  EXPECT_EQ(newest->get(), jobs[2].get());
  auto again = table.job("j0");  // forgotten: a new mirror, read from the database
  ASSERT_TRUE(again.ok());
  EXPECT_NE(again->get(), jobs[0].get());
  ASSERT_TRUE(waitFor(*again, JobState::kSucceeded));
  EXPECT_EQ((*again)->snapshot().result->arrays[0].values.size(), 1000u);
}

}  // namespace
}  // namespace meshattn::server
