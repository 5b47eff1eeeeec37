// meshattn-worker: a process that runs the deployment's jobs from the shared queue, with no gRPC
// front end (the distributed mode; docs/architecture.md).
//
//   shared queue --claim--> ClusterRunner -> WorkerPool -> TaskRunner (operators on the shared
//   volume, models from --models) -> result blob -> shared queue
//
// It takes only jobs of the models it has loaded (name@version), so during a rolling update old
// and new workers never run each other's versions. SIGTERM or SIGINT: claims stop, running jobs
// finish for --grace_seconds, the rest are handed back to the queue (no attempt counted), and the
// process exits 0. A SIGKILL leaves its leases to expire; another process's reaper requeues them.
// With --metrics_listen it serves /metrics, /healthz and /readyz (not ready once it drains).
#pragma once

#include <cstdint>
#include <string>

namespace meshattn::cluster {

struct WorkerProcessConfig {
  std::string database;                           // required: libpq connection string
  std::string blob_directory;                     // required: the shared volume
  std::string models = "models";                  // model cards folder
  int workers = 1;                                // worker threads
  int threads = 0;                                // thread budget of all workers (0: the cores)
  int64_t queue_capacity = 64;                    // the deployment's backlog limit (for the queue's options)
  int max_attempts = 3;                           // claims of a job before it ends FAILED
  double lease_seconds = 10;                      // a claim lives this long without a heartbeat
  double grace_seconds = 20;                      // SIGTERM: running jobs finish for this long
  int64_t cache_memory_bytes = int64_t{2} << 30;  // operator LRU
  int64_t cache_disk_bytes = int64_t{10} << 30;   // operators on the shared volume (0: no limit)
  int64_t memory_budget_bytes = 0;                // all running tasks together (0: 3/4 of the limit)
  int max_eigenpairs = 512;
  std::string runner_id;  // empty: host:pid:random
  // HTTP for Prometheus and the probes (server/metrics_endpoint.h): /metrics (the jobs this
  // process ran, its operator cache), /healthz, /readyz (200 from start until draining). Empty:
  // none.
  std::string metrics_listen;
  double test_hold_seconds = 0;  // tests only (worker_process.cpp, TestHooks)
  std::string test_crash_mesh;   // tests only
};

// Parses the command line (argv[0] the program); --help prints the usage and exits 0, an error exits 2.
// Then runs until SIGTERM / SIGINT; returns the exit code.
int runWorkerProcess(int argc, const char* const* argv);

}  // namespace meshattn::cluster
