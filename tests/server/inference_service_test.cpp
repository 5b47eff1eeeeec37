// InferenceService without gRPC: draining when a job is stuck past every check point; ListJobs
// pages.
#include "server/inference_service.h"

#include <gtest/gtest.h>

#include <chrono>
#include <condition_variable>
#include <filesystem>
#include <mutex>
#include <thread>

#include "tests/scratch_directory.h"
#include "worker/geometry/icosphere.h"
#include "worker/geometry/mesh_io.h"
#include "worker/tasks/model_registry.h"

namespace meshattn::server {
namespace {

using Clock = std::chrono::steady_clock;

// A latch the worker waits on before its task runs, outside every check point: what a solver
// stuck in a loop without check points looks like to the service.
struct StuckWorker {
  std::mutex mutex;
  std::condition_variable changed;
  bool entered = false;
  bool released = false;
  void hold() {
    std::unique_lock<std::mutex> lock(mutex);
    entered = true;
    changed.notify_all();
    changed.wait(lock, [&] { return released; });
  }
  bool waitEntered(std::chrono::seconds limit) {
    std::unique_lock<std::mutex> lock(mutex);
    return changed.wait_for(lock, limit, [&] { return entered; });
  }
  void release() {
    std::lock_guard<std::mutex> lock(mutex);
    released = true;
    changed.notify_all();
  }
};

Submission computeOperators(const std::string& mesh_id) {
  tasks::ComputeOperatorsTask task;
  task.mesh.id = mesh_id;
  task.operators.eigenpairs = 8;
  Submission s;
  s.spec = task;
  return s;
}

template <typename Predicate>
bool waitFor(Predicate done, std::chrono::seconds limit) {
  const auto until = Clock::now() + limit;
  while (!done()) {
    if (Clock::now() > until) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  return true;
}

TEST(InferenceServiceDrain, AbandonsAJobStuckPastItsCheckPointsAndKeepsTheMeshes) {
  StuckWorker stuck;
  InferenceServiceOptions options;
  options.data_directory = testing::scratchDirectory("drain_stuck");
  options.workers = 1;
  options.runner.before_task = [&] { stuck.hold(); };
  absl::StatusOr<std::unique_ptr<InferenceService>> created = InferenceService::create(
      options, std::make_unique<tasks::ModelRegistry>(std::vector<std::shared_ptr<const tasks::ServedModel>>{}));
  ASSERT_TRUE(created.ok()) << created.status();
  std::unique_ptr<InferenceService> service = *std::move(created);

  geometry::LoadedMesh loaded;
  loaded.mesh = geometry::icosphere(2);
  absl::StatusOr<MeshStore::PutResult> put = service->meshStore().put(loaded, "ico", "obj", 0);
  ASSERT_TRUE(put.ok()) << put.status();
  const std::string id = put->record.id;
  absl::StatusOr<pool::JobPtr> job = service->submit(computeOperators(id));
  ASSERT_TRUE(job.ok()) << job.status();
  ASSERT_TRUE(stuck.waitEntered(std::chrono::seconds(10)));

  // No grace, 200 ms for the cancelled job to reach a check point: it never does.
  const auto start = Clock::now();
  service->drain(std::chrono::milliseconds(0), std::chrono::milliseconds(200));
  const double seconds = std::chrono::duration<double>(Clock::now() - start).count();
  EXPECT_GE(seconds, 0.2);
  EXPECT_LT(seconds, 5.0);  // drain returns although the job does not stop
  EXPECT_EQ(service->abandonedJobs(), 1);
  EXPECT_EQ(service->runningJobs(), 1);
  EXPECT_TRUE(service->draining());
  EXPECT_TRUE((*job)->cancelRequested());
  EXPECT_EQ((*job)->snapshot().state, pool::JobState::kRunning);
  EXPECT_GE(service->longestStallSeconds(), 0.2);  // what turns the health check NOT_SERVING
  absl::StatusOr<pool::JobPtr> refused = service->submit(computeOperators(id));
  EXPECT_EQ(refused.status().code(), absl::StatusCode::kUnavailable);
  service->drain(std::chrono::milliseconds(0));  // idempotent: returns at once
  EXPECT_TRUE(service->meshStore().record(id).ok());

  // Let go, the job reaches its first check point and ends cancelled; the service is then
  // destroyed normally (its threads joined), and the mesh is still stored for the next process.
  stuck.release();
  ASSERT_TRUE(waitFor([&] { return service->runningJobs() == 0; }, std::chrono::seconds(30)));
  EXPECT_EQ((*job)->snapshot().state, pool::JobState::kCancelled);
  service.reset();
  absl::StatusOr<std::unique_ptr<MeshStore>> reopened =
      MeshStore::open(MeshStoreOptions{(std::filesystem::path(options.data_directory) / "meshes").string()});
  ASSERT_TRUE(reopened.ok()) << reopened.status();
  EXPECT_TRUE((*reopened)->record(id).ok());
}

// ListJobs pages newest first with tokens that survive new submissions, and filter by state
// within a page; a bad token names the field.
TEST(InferenceServiceJobs, ListJobsPagesWithStableTokens) {
  InferenceServiceOptions options;
  options.data_directory = testing::scratchDirectory("list_jobs");
  options.workers = 1;
  absl::StatusOr<std::unique_ptr<InferenceService>> created = InferenceService::create(
      options, std::make_unique<tasks::ModelRegistry>(std::vector<std::shared_ptr<const tasks::ServedModel>>{}));
  ASSERT_TRUE(created.ok()) << created.status();
  std::unique_ptr<InferenceService> service = *std::move(created);
  geometry::LoadedMesh loaded;
  loaded.mesh = geometry::icosphere(1);
  const std::string id = service->meshStore().put(loaded, "ico", "obj", 0)->record.id;
  std::vector<std::string> submitted;
  for (int k = 0; k < 7; ++k) submitted.push_back((*service->submit(computeOperators(id)))->id());
  ASSERT_TRUE(waitFor(
      [&] {
        const auto all = service->listJobs(0, std::nullopt);
        for (const pool::JobPtr& j : all->first)
          if (!pool::isTerminal(j->snapshot().state)) return false;
        return true;
      },
      std::chrono::seconds(60)));

  std::vector<std::string> seen;
  std::string token;
  int pages = 0;
  do {
    auto page = service->listJobs(3, std::nullopt, token);
    ASSERT_TRUE(page.ok()) << page.status();
    for (const pool::JobPtr& j : page->first) seen.push_back(j->id());
    token = page->second;
    ++pages;
    // A submission between pages does not move the next page.
    if (pages == 1) (void)service->submit(computeOperators(id));
  } while (!token.empty());
  EXPECT_EQ(pages, 3);
  EXPECT_EQ(seen, std::vector<std::string>(submitted.rbegin(), submitted.rend()));
  auto none = service->listJobs(3, pool::JobState::kFailed);
  ASSERT_TRUE(none.ok());
  EXPECT_TRUE(none->first.empty());
  EXPECT_TRUE(none->second.empty());
  EXPECT_EQ(service->listJobs(3, std::nullopt, "x").status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace meshattn::server
