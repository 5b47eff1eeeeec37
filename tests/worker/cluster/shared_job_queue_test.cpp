// The shared queue against a real PostgreSQL (tests/postgres_fixture.h): order, model matching,
// leases, the attempt cap, deadlines, cancellation, admission, paging, a database restart.
#include "worker/cluster/shared_job_queue.h"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <set>
#include <thread>

#include "tests/postgres_fixture.h"
#include "worker/runtime/status_details.h"

namespace meshattn::cluster {
namespace {

using pool::JobState;

class SharedJobQueueTest : public testing::PostgresTest {
 protected:
  void SetUp() override {
    PostgresTest::SetUp();
    emptyTable("meshattn_jobs");  // each test starts from an empty queue
  }
  SharedJobQueue queue(SharedJobQueueOptions o = {}) { return SharedJobQueue(*pool_, o); }
  static SharedJobQueueOptions options(const std::function<void(SharedJobQueueOptions&)>& set) {
    SharedJobQueueOptions o;
    set(o);
    return o;
  }
  static SharedJobSpec spec(const std::string& id, int priority = 0, const std::string& model = "") {
    SharedJobSpec s;
    s.id = id;
    s.kind = "describe";
    s.spec = "{}";
    s.model = model;
    s.priority = priority;
    return s;
  }
};

std::string claimId(SharedJobQueue& q, const std::string& runner, const std::vector<std::string>& models = {}) {
  auto c = q.claim(runner, models);
  EXPECT_TRUE(c.ok()) << c.status();
  return c.ok() && c->has_value() ? (*c)->spec.id : "";
}

TEST_F(SharedJobQueueTest, MigrationsApplyOnceFromConcurrentProcesses) {
  std::vector<std::thread> threads;
  std::atomic<int> ok{0};
  for (int i = 0; i < 4; ++i) {
    threads.emplace_back([&] {
      auto own_pool = newPool();
      PostgresPool& own = *own_pool;
      auto v = applyMigrations(own);
      if (v.ok() && *v == schemaMigrations().back().version) ++ok;
    });
  }
  for (auto& t : threads) t.join();
  EXPECT_EQ(ok.load(), 4);
  int rows = 0;
  ASSERT_TRUE(pool_
                  ->run([&](pqxx::connection& c) {
                    pqxx::read_transaction tx(c);
                    rows = tx.exec("SELECT count(*) FROM meshattn_schema_migrations")[0][0].as<int>();
                    return absl::OkStatus();
                  })
                  .ok());
  EXPECT_EQ(rows, int(schemaMigrations().size()));
}

TEST_F(SharedJobQueueTest, ClaimsByPriorityThenSubmissionOrder) {
  SharedJobQueue q = queue();
  for (auto [id, p] : std::vector<std::pair<std::string, int>>{{"low", 0}, {"mid1", 5}, {"mid2", 5}, {"high", 9}}) {
    ASSERT_TRUE(q.submit(spec(id, p)).ok());
  }
  EXPECT_EQ(claimId(q, "r"), "high");
  EXPECT_EQ(claimId(q, "r"), "mid1");
  EXPECT_EQ(claimId(q, "r"), "mid2");
  EXPECT_EQ(claimId(q, "r"), "low");
  EXPECT_EQ(claimId(q, "r"), "");
}

TEST_F(SharedJobQueueTest, RunnersTakeOnlyModelsTheyHaveLoaded) {
  SharedJobQueue q = queue();
  ASSERT_TRUE(q.submit(spec("needs-a", 9, "a@1")).ok());
  ASSERT_TRUE(q.submit(spec("any", 0, "")).ok());
  EXPECT_EQ(claimId(q, "r", {"a@2", "b@1"}), "any");  // another version of a is not a
  EXPECT_EQ(claimId(q, "r", {"b@1"}), "");
  EXPECT_EQ(claimId(q, "r", {"b@1", "a@1"}), "needs-a");
}

TEST_F(SharedJobQueueTest, ConcurrentRunnersClaimEveryJobExactlyOnce) {
  SharedJobQueue q = queue(options([](SharedJobQueueOptions& o) { o.capacity = 1000; }));
  for (int i = 0; i < 60; ++i) ASSERT_TRUE(q.submit(spec("j" + std::to_string(i), i % 3)).ok());
  std::mutex m;
  std::multiset<std::string> claimed;
  std::vector<std::thread> runners;
  for (int r = 0; r < 6; ++r) {
    runners.emplace_back([&, r] {
      auto own_pool = newPool();
      PostgresPool& own = *own_pool;
      SharedJobQueue mine(own, {});
      for (int n = 0; n < 100; ++n) {
        auto c = mine.claim("runner" + std::to_string(r), {});
        if (!c.ok() || !c->has_value()) break;
        std::lock_guard<std::mutex> lock(m);
        claimed.insert((*c)->spec.id);
      }
    });
  }
  for (auto& t : runners) t.join();
  EXPECT_EQ(claimed.size(), 60u);
  EXPECT_EQ(std::set<std::string>(claimed.begin(), claimed.end()).size(), 60u);
}

TEST_F(SharedJobQueueTest, CancellationOfQueuedAndRunningJobs) {
  SharedJobQueue q = queue();
  ASSERT_TRUE(q.submit(spec("queued")).ok());
  auto c = q.cancel("queued");
  ASSERT_TRUE(c.ok());
  EXPECT_EQ(c->state, JobState::kCancelled);
  EXPECT_TRUE(absl::IsCancelled(c->status));
  EXPECT_EQ(claimId(q, "r"), "");

  ASSERT_TRUE(q.submit(spec("running")).ok());
  ASSERT_EQ(claimId(q, "r"), "running");
  auto before = q.heartbeat("running", "r", "model", 0.5);
  ASSERT_TRUE(before.ok());
  EXPECT_FALSE(before->cancel_requested);
  c = q.cancel("running");  // from any front end: only the flag, the runner stops at a check point
  ASSERT_TRUE(c.ok());
  EXPECT_EQ(c->state, JobState::kRunning);
  EXPECT_TRUE(c->cancel_requested);
  auto after = q.heartbeat("running", "r", "model", 0.6);
  ASSERT_TRUE(after.ok());
  EXPECT_TRUE(after->cancel_requested);
  ASSERT_TRUE(q.finish("running", "r", absl::CancelledError("stopped at a check point"), "").ok());
  auto done = q.get("running");
  ASSERT_TRUE(done.ok());
  EXPECT_EQ(done->state, JobState::kCancelled);
  EXPECT_EQ(done->status.message(), "stopped at a check point");
  EXPECT_TRUE(absl::IsNotFound(q.cancel("nope").status()));
}

TEST_F(SharedJobQueueTest, AnExpiredLeaseGoesBackToTheQueueAndItsOldRunnerLosesIt) {
  SharedJobQueue q = queue(options([](SharedJobQueueOptions& o) { o.lease_seconds = 0.2; }));
  ASSERT_TRUE(q.submit(spec("job")).ok());
  ASSERT_EQ(claimId(q, "dead"), "job");
  auto reaped = q.reapExpired();
  ASSERT_TRUE(reaped.ok());
  EXPECT_EQ(*reaped, 0);  // still leased
  std::this_thread::sleep_for(std::chrono::milliseconds(400));
  reaped = q.reapExpired();
  ASSERT_TRUE(reaped.ok());
  EXPECT_EQ(*reaped, 1);
  auto r = q.get("job");
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->state, JobState::kQueued);
  EXPECT_EQ(r->attempts, 1);
  ASSERT_EQ(claimId(q, "alive"), "job");
  auto hb = q.heartbeat("job", "dead", "x", 0);
  ASSERT_TRUE(hb.ok());
  EXPECT_TRUE(hb->lease_lost);
  EXPECT_TRUE(absl::IsFailedPrecondition(q.finish("job", "dead", absl::OkStatus(), "result/x")));
  ASSERT_TRUE(q.finish("job", "alive", absl::OkStatus(), "result/abc").ok());
  r = q.get("job");
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->state, JobState::kSucceeded);
  EXPECT_EQ(r->result_blob, "result/abc");
  EXPECT_EQ(r->attempts, 2);
  EXPECT_DOUBLE_EQ(r->fraction, 1.0);
}

TEST_F(SharedJobQueueTest, SmallResultsTravelInTheRowBitForBit) {
  SharedJobQueue q = queue();
  ASSERT_TRUE(q.submit(spec("job")).ok());
  ASSERT_EQ(claimId(q, "r"), "job");
  std::string bytes(1000, '\0');
  for (size_t i = 0; i < bytes.size(); ++i) bytes[i] = char(i * 37);  // every byte value, NULs too
  ASSERT_TRUE(q.finish("job", "r", absl::OkStatus(), "", bytes).ok());
  auto r = q.get("job");
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->result_inline, bytes);
  EXPECT_EQ(r->result_blob, "");
  ASSERT_TRUE(q.submit(spec("big")).ok());
  ASSERT_EQ(claimId(q, "r"), "big");
  EXPECT_TRUE(absl::IsInvalidArgument(
      q.finish("big", "r", absl::OkStatus(), "", std::string(SharedJobQueue::kInlineResultBytes + 1, 'x'))));
  auto listed = q.list(10, "", std::nullopt);
  ASSERT_TRUE(listed.ok());
  EXPECT_TRUE(listed->first.back().result_inline.empty());  // listings leave the bytes out
}

TEST_F(SharedJobQueueTest, HeartbeatsKeepALeaseAlive) {
  SharedJobQueue q = queue(options([](SharedJobQueueOptions& o) { o.lease_seconds = 0.3; }));
  ASSERT_TRUE(q.submit(spec("job")).ok());
  ASSERT_EQ(claimId(q, "r"), "job");
  for (int i = 0; i < 5; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    auto hb = q.heartbeat("job", "r", "stage", 0.1 * i);
    ASSERT_TRUE(hb.ok());
    EXPECT_FALSE(hb->lease_lost);
    auto reaped = q.reapExpired();
    ASSERT_TRUE(reaped.ok());
    EXPECT_EQ(*reaped, 0);
  }
  auto r = q.get("job");
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->stage, "stage");
  EXPECT_NEAR(r->fraction, 0.4, 1e-12);
}

TEST_F(SharedJobQueueTest, AJobThatKeepsKillingItsRunnersEndsFailedAfterTheCap) {
  SharedJobQueue q = queue(options([](SharedJobQueueOptions& o) {
    o.max_attempts = 2;
    o.lease_seconds = 0.1;
  }));
  ASSERT_TRUE(q.submit(spec("poison", 9)).ok());
  ASSERT_TRUE(q.submit(spec("fine", 0)).ok());
  for (int attempt = 0; attempt < 2; ++attempt) {
    ASSERT_EQ(claimId(q, "victim" + std::to_string(attempt)), "poison");
    std::this_thread::sleep_for(std::chrono::milliseconds(250));
    ASSERT_TRUE(q.reapExpired().ok());
  }
  auto r = q.get("poison");
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->state, JobState::kFailed);
  EXPECT_TRUE(absl::IsInternal(r->status));
  EXPECT_NE(r->status.message().find("tried 2 times"), std::string::npos) << r->status;
  EXPECT_EQ(claimId(q, "healthy"), "fine");
}

TEST_F(SharedJobQueueTest, DeadlinesUseTheDatabaseClock) {
  SharedJobQueue q = queue();
  SharedJobSpec s = spec("short");
  s.timeout_seconds = 0.1;
  ASSERT_TRUE(q.submit(s).ok());
  SharedJobSpec l = spec("long");
  l.timeout_seconds = 3600;
  ASSERT_TRUE(q.submit(l).ok());
  auto fresh = q.get("long");
  ASSERT_TRUE(fresh.ok());
  ASSERT_TRUE(fresh->seconds_to_deadline.has_value());
  EXPECT_GT(*fresh->seconds_to_deadline, 3590);
  EXPECT_NEAR(*fresh->spec.timeout_seconds, 3600, 1e-6);
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  EXPECT_EQ(claimId(q, "r"), "long");  // the passed deadline is never claimed
  auto reaped = q.reapExpired();       // and any process's reaper ends it
  ASSERT_TRUE(reaped.ok());
  EXPECT_EQ(*reaped, 1);
  auto r = q.get("short");
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->state, JobState::kExpired);
  EXPECT_TRUE(absl::IsDeadlineExceeded(r->status));
  EXPECT_LT(*r->seconds_to_deadline, 0);
}

TEST_F(SharedJobQueueTest, AdmissionOnTheGlobalBacklogWithARetryDelay) {
  SharedJobQueue q = queue(options([](SharedJobQueueOptions& o) {
    o.capacity = 3;
    o.retry_delay_seconds = 2.5;
  }));
  SharedJobSpec keyed = spec("keyed");
  keyed.idempotency_key = "k1";
  ASSERT_TRUE(q.submit(keyed).ok());
  ASSERT_TRUE(q.submit(spec("b")).ok());
  ASSERT_TRUE(q.submit(spec("c")).ok());
  auto full = q.submit(spec("d"));
  ASSERT_TRUE(absl::IsResourceExhausted(full.status())) << full.status();
  EXPECT_EQ(runtime::retryDelayOf(full.status()), 2.5);
  // The same idempotency key names the first job, even with the queue full.
  SharedJobSpec again = spec("other-id");
  again.idempotency_key = "k1";
  auto same = q.submit(again);
  ASSERT_TRUE(same.ok()) << same.status();
  EXPECT_EQ(same->spec.id, "keyed");
  auto backlog = q.backlog();
  ASSERT_TRUE(backlog.ok());
  EXPECT_EQ(*backlog, 3);
  ASSERT_EQ(claimId(q, "r"), "keyed");
  EXPECT_TRUE(q.submit(spec("d")).ok());  // room again
}

TEST_F(SharedJobQueueTest, ListPagesNewestFirstWithTokensAnyProcessAccepts) {
  SharedJobQueue q = queue(options([](SharedJobQueueOptions& o) { o.capacity = 100; }));
  for (int i = 0; i < 25; ++i) ASSERT_TRUE(q.submit(spec("j" + std::to_string(i))).ok());
  ASSERT_TRUE(q.cancel("j3").ok());
  std::vector<std::string> seen;
  std::string token;
  int pages = 0;
  do {
    auto other_pool = newPool();  // another front end continues the listing
    PostgresPool& other = *other_pool;
    SharedJobQueue oq(other, {});
    auto page = oq.list(10, token, std::nullopt);
    ASSERT_TRUE(page.ok()) << page.status();
    for (const auto& r : page->first) seen.push_back(r.spec.id);
    token = page->second;
    ++pages;
  } while (!token.empty() && pages < 10);
  EXPECT_EQ(pages, 3);
  ASSERT_EQ(seen.size(), 25u);
  EXPECT_EQ(seen.front(), "j24");
  EXPECT_EQ(seen.back(), "j0");
  auto cancelled = q.list(10, "", JobState::kCancelled);
  ASSERT_TRUE(cancelled.ok());
  ASSERT_EQ(cancelled->first.size(), 1u);
  EXPECT_EQ(cancelled->first[0].spec.id, "j3");
  auto bad = q.list(10, "not-a-token", std::nullopt);
  ASSERT_TRUE(absl::IsInvalidArgument(bad.status()));
  EXPECT_EQ(runtime::fieldOf(bad.status()), "page_token");
}

TEST_F(SharedJobQueueTest, ReleaseHandsAJobBackWithoutCountingTheAttempt) {
  SharedJobQueue q = queue();
  ASSERT_TRUE(q.submit(spec("job")).ok());
  ASSERT_EQ(claimId(q, "stopping"), "job");
  ASSERT_TRUE(q.release("job", "stopping").ok());
  auto r = q.get("job");
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->state, JobState::kQueued);
  EXPECT_EQ(r->attempts, 0);
  EXPECT_EQ(claimId(q, "next"), "job");
}

TEST_F(SharedJobQueueTest, WatchersSeeEveryVersionChange) {
  SharedJobQueue q = queue();
  auto submitted = q.submit(spec("job"));
  ASSERT_TRUE(submitted.ok());
  auto none = q.changedSince({{"job", submitted->version}});
  ASSERT_TRUE(none.ok());
  EXPECT_TRUE(none->empty());
  ASSERT_EQ(claimId(q, "r"), "job");
  auto changed = q.changedSince({{"job", submitted->version}, {"absent", 0}});
  ASSERT_TRUE(changed.ok());
  ASSERT_EQ(changed->size(), 1u);
  EXPECT_EQ((*changed)[0].state, JobState::kRunning);
  EXPECT_GT((*changed)[0].version, submitted->version);
}

TEST_F(SharedJobQueueTest, PruneKeepsTheNewestFinishedJobsAndReturnsTheBlobsNoJobNames) {
  SharedJobQueue q = queue();
  // j0..j3 with their own blobs, except that j1 and the kept j3 share one (content addressed).
  const std::vector<std::string> blobs = {"result/0", "result/shared", "result/2", "result/shared"};
  for (int i = 0; i < 4; ++i) {
    ASSERT_TRUE(q.submit(spec("j" + std::to_string(i))).ok());
    ASSERT_EQ(claimId(q, "r"), "j" + std::to_string(i));
    ASSERT_TRUE(q.finish("j" + std::to_string(i), "r", absl::OkStatus(), blobs[i]).ok());
  }
  ASSERT_TRUE(q.submit(spec("waiting")).ok());
  auto pruned = q.pruneFinished(1);
  ASSERT_TRUE(pruned.ok());
  EXPECT_EQ(std::set<std::string>(pruned->begin(), pruned->end()), (std::set<std::string>{"result/0", "result/2"}));
  EXPECT_TRUE(q.get("j3").ok());
  EXPECT_TRUE(q.get("waiting").ok());
  EXPECT_TRUE(absl::IsNotFound(q.get("j0").status()));
}

// The result budget: the newest finished jobs are kept while their results fit it together (and
// the newest always, however large); older ones go with the blobs no remaining job names. Inline
// results count their own size.
TEST_F(SharedJobQueueTest, PruneHoldsTheFinishedResultsToTheirByteBudget) {
  SharedJobQueue q = queue();
  const std::vector<int64_t> sizes = {400, 300, 200, 100};  // j0 oldest
  for (int i = 0; i < 4; ++i) {
    const std::string id = "j" + std::to_string(i);
    ASSERT_TRUE(q.submit(spec(id)).ok());
    ASSERT_EQ(claimId(q, "r"), id);
    ASSERT_TRUE(q.finish(id, "r", absl::OkStatus(), "result/" + std::to_string(i), "", sizes[i]).ok());
  }
  ASSERT_TRUE(q.submit(spec("inline")).ok());
  ASSERT_EQ(claimId(q, "r"), "inline");
  ASSERT_TRUE(q.finish("inline", "r", absl::OkStatus(), "", std::string(50, 'x')).ok());
  EXPECT_EQ(*q.finishedResultBytes(), 1050);
  // 650 bytes: inline (50) + j3 (100) + j2 (200) + j1 (300) = 650 fit; j0 does not.
  auto pruned = q.pruneFinished(100, 650);
  ASSERT_TRUE(pruned.ok()) << pruned.status();
  EXPECT_EQ(*pruned, std::vector<std::string>{"result/0"});
  EXPECT_EQ(*q.finishedResultBytes(), 650);
  EXPECT_TRUE(q.get("j1").ok());
  // 100 bytes: only the newest stays, even though the budget is below the next one's size.
  pruned = q.pruneFinished(100, 100);
  ASSERT_TRUE(pruned.ok());
  EXPECT_EQ(std::set<std::string>(pruned->begin(), pruned->end()),
            (std::set<std::string>{"result/1", "result/2", "result/3"}));
  EXPECT_TRUE(q.get("inline").ok());
  EXPECT_TRUE(absl::IsNotFound(q.get("j3").status()));
  EXPECT_EQ(*q.finishedResultBytes(), 50);
  // No budget: nothing more goes; a budget below the newest alone keeps it too; budgets past
  // 32 bits are budgets like any other.
  EXPECT_TRUE(q.pruneFinished(100, 0)->empty());
  EXPECT_TRUE(q.pruneFinished(100, int64_t{4} << 30)->empty());
  EXPECT_TRUE(q.pruneFinished(100, 1)->empty());
  EXPECT_TRUE(q.get("inline").ok());
}

TEST_F(SharedJobQueueTest, ADatabaseRestartLosesNoAcknowledgedJob) {
  SharedJobQueue q = queue();
  ASSERT_TRUE(q.submit(spec("before")).ok());  // a pooled connection now exists
  ASSERT_TRUE(postgres_->stop().ok());
  auto down = q.submit(spec("while-down"));
  EXPECT_TRUE(absl::IsUnavailable(down.status())) << down.status();
  ASSERT_TRUE(postgres_->restart().ok());
  auto after = q.submit(spec("after"));  // the broken pooled connection is replaced
  ASSERT_TRUE(after.ok()) << after.status();
  EXPECT_TRUE(q.get("before").ok());
  EXPECT_TRUE(absl::IsNotFound(q.get("while-down").status()));
}

}  // namespace
}  // namespace meshattn::cluster
