#include "worker/cluster/worker_process.h"

#include <pthread.h>
#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <filesystem>
#include <iostream>
#include <thread>

#include "nlohmann/json.hpp"
#include "server/metrics_endpoint.h"
#include "server/service_metrics.h"
#include "tools/command_line.h"
#include "worker/cache/operator_cache.h"
#include "worker/cluster/advisory_lock.h"
#include "worker/cluster/blob_store.h"
#include "worker/cluster/cluster_runner.h"
#include "worker/cluster/postgres_pool.h"
#include "worker/cluster/schema_migrations.h"
#include "worker/cluster/shared_job_queue.h"
#include "worker/cluster/shared_mesh_index.h"
#include "worker/cluster/shared_operator_index.h"
#include "worker/geometry/kernel_path.h"
#include "worker/geometry/scratch_buffer.h"
#include "worker/pool/worker_pool.h"
#include "worker/runtime/process_setup.h"
#include "worker/tasks/model_registry.h"
#include "worker/tasks/task_runner.h"

namespace meshattn::cluster {
namespace {

tools::CommandLine commandLine(WorkerProcessConfig& c) {
  tools::CommandLine cl("meshattn-worker", "--database DSN --blob_directory DIR [options]",
                        "Runs jobs of the deployment's shared queue (the distributed mode of meshattn-server).");
  cl.option("database", &c.database, "PostgreSQL connection string of the shared state (required)")
      .option("blob_directory", &c.blob_directory, "the shared volume of blobs and operators (required)")
      .option("models", &c.models, "model cards folder")
      .option("workers", &c.workers, "worker threads")
      .option("threads", &c.threads, "thread budget of all workers together (0: the cores)")
      .option("queue_capacity", &c.queue_capacity, "the deployment's queued jobs before RESOURCE_EXHAUSTED")
      .option("max_attempts", &c.max_attempts, "claims of a job before it ends FAILED")
      .option("lease_seconds", &c.lease_seconds, "a claim lives this long without a heartbeat")
      .option("grace_seconds", &c.grace_seconds, "on SIGTERM, running jobs finish for this long, then go back")
      .option("cache_memory_bytes", &c.cache_memory_bytes, "operator cache in memory")
      .option("cache_disk_bytes", &c.cache_disk_bytes,
              "operator cache on the shared volume, for the whole deployment (0: no limit)")
      .option("memory_budget_bytes", &c.memory_budget_bytes, "memory of all running tasks (0: 3/4 of the limit)")
      .option("max_eigenpairs", &c.max_eigenpairs, "most eigenpairs a job may ask for")
      .option("runner_id", &c.runner_id, "this runner's id in the queue (empty: host:pid:random)")
      .option("metrics_listen", &c.metrics_listen, "HOST:PORT of /metrics, /healthz, /readyz (empty: none)")
      .option("test_hold_seconds", &c.test_hold_seconds, "tests only: each job first waits this long at check points")
      .option("test_crash_mesh", &c.test_crash_mesh, "tests only: a job on this mesh id kills the process");
  return cl;
}

// Test-only behaviour for the cluster fault suite (tests/cluster/), off unless its flags are set:
// every job first waits `hold_seconds` at check points (asleep: faults cost no CPU), and a job
// on `crash_mesh` kills its own process, as a solver segfault or the OOM killer would.
class TestHooks : public pool::JobExecutor {
 public:
  TestHooks(pool::JobExecutor& inner, double hold_seconds, std::string crash_mesh)
      : inner_(inner), hold_seconds_(hold_seconds), crash_mesh_(std::move(crash_mesh)) {}
  void prepareThread(int threads) override { inner_.prepareThread(threads); }
  int64_t reservationBytes(const pool::Job& job) override { return inner_.reservationBytes(job); }
  absl::StatusOr<tasks::TaskResult> execute(pool::Job& job) override {
    if (!crash_mesh_.empty() && tasks::primaryMesh(job.spec()).id == crash_mesh_) ::kill(::getpid(), SIGKILL);
    const geometry::Progress progress = job.progress();
    const auto start = std::chrono::steady_clock::now();
    for (double t = 0; t < hold_seconds_;
         t = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count()) {
      progress.report("test_hold", t / hold_seconds_);
      if (progress.is_cancelled()) return absl::CancelledError("cancelled while held (test hook)");
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return inner_.execute(job);
  }

 private:
  pool::JobExecutor& inner_;
  double hold_seconds_;
  std::string crash_mesh_;
};

// One JSON line per event, as meshattn-server logs.
void log(const std::string& event, const std::string& detail) {
  std::cerr << nlohmann::json{{"component", "meshattn-worker"}, {"event", event}, {"detail", detail}}.dump() << "\n";
}

// The operator cache on the shared volume: computed once across processes (an advisory lock per
// key), its disk budget the deployment's (the shared index).
cache::OperatorCacheOptions sharedCacheOptions(const WorkerProcessConfig& c, PostgresPool& database,
                                               SharedOperatorIndex& index) {
  cache::OperatorCacheOptions co;
  co.directory = (std::filesystem::path(c.blob_directory) / "operators").string();
  co.memory_budget_bytes = c.cache_memory_bytes;
  co.disk_budget_bytes = c.cache_disk_bytes;
  co.cross_process_lock = [&database](const std::string& key, const std::function<bool()>& cancelled) {
    return acquireAdvisoryLock(database, "operators/" + key, cancelled);
  };
  co.shared_index = &index;  // --cache_disk_bytes is the deployment's budget
  return co;
}

tasks::TaskRunnerOptions runnerOptions(const WorkerProcessConfig& c) {
  tasks::TaskRunnerOptions to;
  to.memory_budget_bytes = c.memory_budget_bytes;
  to.max_eigenpairs = c.max_eigenpairs;
  return to;
}

SharedJobQueueOptions queueOptions(const WorkerProcessConfig& c) {
  SharedJobQueueOptions qo;
  qo.capacity = c.queue_capacity;
  qo.max_attempts = c.max_attempts;
  qo.lease_seconds = c.lease_seconds;
  return qo;
}

// Stops claiming, lets the running jobs finish for `grace_seconds`, then hands back what still
// runs and waits up to 10 s for it to stop at a check point.
void drainWorkers(ClusterRunner& source, pool::WorkerPool& workers, double grace_seconds) {
  source.close();
  const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(grace_seconds);
  while (std::chrono::steady_clock::now() < until && workers.running() > 0) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  source.handBack();
  const auto stop_by = std::chrono::steady_clock::now() + std::chrono::seconds(10);
  while (std::chrono::steady_clock::now() < stop_by && workers.running() > 0) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
}

// /metrics (the process's registry and its operator cache), /healthz, and /readyz until it drains.
absl::StatusOr<std::unique_ptr<server::MetricsEndpoint>> startEndpoint(
    const std::string& listen, std::shared_ptr<prometheus::Registry> registry,
    std::shared_ptr<server::OperatorCacheCollector> cache, const std::atomic<bool>& draining) {
  absl::StatusOr<std::unique_ptr<server::MetricsEndpoint>> e = server::MetricsEndpoint::start(listen);
  if (!e.ok()) return e.status();
  (*e)->add(std::move(registry));
  (*e)->add(std::move(cache));
  (*e)->setReadiness([&draining] { return !draining.load(); });
  return e;
}

int run(WorkerProcessConfig c, sigset_t& signals) {
  runtime::ProcessOptions process;
  process.threads = c.threads;
  const int threads = runtime::configureProcess(process);
  PostgresPool database(PostgresOptions{c.database});
  if (absl::StatusOr<int> schema = applyMigrations(database); !schema.ok()) {
    log("start_failed", std::string(schema.status().message()));
    return 1;
  }
  absl::StatusOr<std::unique_ptr<VolumeBlobStore>> blobs =
      VolumeBlobStore::open({(std::filesystem::path(c.blob_directory) / "blobs").string()});
  absl::StatusOr<std::unique_ptr<tasks::ModelRegistry>> models = tasks::ModelRegistry::load(c.models);
  if (!blobs.ok() || !models.ok()) {
    log("start_failed", std::string((!blobs.ok() ? blobs.status() : models.status()).message()));
    return 1;
  }
  SharedOperatorIndex operator_index(database);
  cache::OperatorCache operators(sharedCacheOptions(c, database, operator_index));
  tasks::TaskRunner runner(operators, **models, runnerOptions(c));
  SharedJobQueue queue(database, queueOptions(c));
  SharedMeshIndex meshes(database);
  ClusterRunnerOptions ro;
  ro.runner_id = c.runner_id;
  for (const auto& m : (*models)->models()) ro.models.push_back(m->qualifiedName());
  VolumeBlobStore& blob_store = **blobs;
  ClusterRunner source(
      queue, blob_store,
      [&](const std::string& id) -> absl::StatusOr<std::shared_ptr<const geometry::SurfaceMesh>> {
        absl::StatusOr<geometry::SurfaceMesh> m = meshes.load(id, blob_store);
        if (!m.ok()) return m.status();
        return std::make_shared<const geometry::SurfaceMesh>(*std::move(m));
      },
      ro);
  // Metrics and probes: what this process ran, its operator cache; ready until it drains.
  auto registry = std::make_shared<prometheus::Registry>();
  server::ServiceMetrics metrics(*registry);
  auto cache_collector = std::make_shared<server::OperatorCacheCollector>(operators);
  std::atomic<bool> draining{false};
  std::unique_ptr<server::MetricsEndpoint> endpoint;
  if (!c.metrics_listen.empty()) {
    absl::StatusOr<std::unique_ptr<server::MetricsEndpoint>> e =
        startEndpoint(c.metrics_listen, registry, cache_collector, draining);
    if (!e.ok()) {
      log("start_failed", std::string(e.status().message()));
      return 1;
    }
    endpoint = *std::move(e);
  }
  pool::WorkerPoolOptions po;
  po.workers = c.workers;
  po.thread_budget = threads;
  po.memory_budget_bytes = runner.memoryBudgetBytes();
  po.held_bytes = geometry::scratchBytesRetained;
  TestHooks hooks(runner, c.test_hold_seconds, c.test_crash_mesh);
  pool::WorkerPool workers(source, hooks, po);
  workers.on_result = [&](const pool::Job& job, const absl::StatusOr<tasks::TaskResult>& result) {
    // Counted before the result is published: a client that sees the job end sees it counted.
    metrics.recordOutcome(job, result);
    metrics.setRunningJobs(workers.running());
    source.complete(job, result);
  };
  log("serving", source.runnerId() + ", " + std::to_string(ro.models.size()) + " models, " + std::to_string(c.workers) +
                     " workers, " + geometry::kernelPathName(geometry::kernelPath()) + " kernels" +
                     (endpoint ? ", metrics port " + std::to_string(endpoint->port()) : ""));
  int signal = 0;
  sigwait(&signals, &signal);
  draining = true;
  log("draining", signal == SIGTERM ? "SIGTERM" : "SIGINT");
  drainWorkers(source, workers, c.grace_seconds);
  if (workers.running() > 0) {
    // Stuck past every check point: its lease expires and another process requeues the job.
    log("abandoned", std::to_string(workers.running()) + " jobs");
    std::cerr.flush();
    std::_Exit(0);
  }
  workers.join();
  log("stopped", std::to_string(source.claimed()) + " jobs claimed");
  return 0;
}

}  // namespace

int runWorkerProcess(int argc, const char* const* argv) {
  WorkerProcessConfig c;
  tools::CommandLine cl = commandLine(c);
  if (std::optional<int> exit = cl.parseOrExit(argc, argv)) return *exit;
  if (c.database.empty() || c.blob_directory.empty()) {
    std::cerr << "meshattn-worker: --database and --blob_directory are required\n" << cl.usage();
    return 2;
  }
  // SIGTERM / SIGINT are taken by sigwait in run() (blocked before any thread starts).
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);
  return run(std::move(c), signals);
}

}  // namespace meshattn::cluster
