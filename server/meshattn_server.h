// MeshattnServer: the assembled server (gRPC, health, reflection, metrics exposer, the
// InferenceService), used by meshattn-server's main and by the integration tests.
//
// Start-up order: the gRPC port opens first with health NOT_SERVING and every meshattn call
// UNAVAILABLE; then the models load and the service starts; then health turns SERVING. Stop:
// health NOT_SERVING, optional delay (so load balancers notice), then the service drains (queued
// and running work may finish within the grace period, then it is cancelled) while gRPC stops
// accepting calls and waits for the streams to end.
#pragma once

#include <grpcpp/server.h>

#include <atomic>
#include <condition_variable>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

#include "absl/status/statusor.h"
#include "server/bearer_auth.h"
#include "server/grpc_service.h"
#include "server/metrics_endpoint.h"
#include "server/open_inference_service.h"
#include "server/server_config.h"

namespace prometheus {
class Registry;
}  // namespace prometheus

namespace meshattn::server {

// The life of the meshattn-server process: blocks SIGTERM and SIGINT (call it before any thread
// starts), sets up the process (thread budget, allocator), starts the server, loads the models,
// serves until a signal arrives, then stops gracefully. Returns the exit code; a process whose
// stop had to abandon stuck jobs ends at once (their threads would never join).
int runServerProcess(ServerConfig config);

class MeshattnServer {
 public:
  // Opens the ports (health NOT_SERVING). Fails naming the address, the certificate file, ...
  static absl::StatusOr<std::unique_ptr<MeshattnServer>> start(const ServerConfig& config);
  ~MeshattnServer();

  // Loads the models of config.models, then serve(). The registry is built in the .cpp (LibTorch
  // stays out of this header).
  absl::Status loadAndServe();
  // Starts the service on `models`, turns health SERVING.
  absl::Status serve(std::unique_ptr<tasks::ModelRegistry> models);

  // Graceful stop (idempotent).
  void stop();
  // Jobs stop() had to leave running (stuck without check points); see InferenceService::drain.
  int64_t abandonedJobs() const { return service_ ? service_->abandonedJobs() : 0; }
  void wait() { server_->Wait(); }

  int port() const { return port_; }
  int metricsPort() const;
  InferenceService* service() { return service_.get(); }
  prometheus::Registry& registry() { return *registry_; }
  MetricsEndpoint* metrics() { return exposer_.get(); }

 private:
  MeshattnServer() = default;

  ServerConfig config_;
  std::shared_ptr<prometheus::Registry> registry_;
  std::unique_ptr<ServiceMetrics> metrics_;
  std::unique_ptr<BearerAuth> auth_;
  std::unique_ptr<GrpcService> grpc_service_;
  std::unique_ptr<OpenInferenceService> open_inference_;
  std::unique_ptr<grpc::Server> server_;
  std::unique_ptr<InferenceService> service_;
  std::shared_ptr<OperatorCacheCollector> cache_collector_;
  int port_ = 0;
  bool stopped_ = false;
  std::atomic<bool> serving_{false};  // what /readyz reports
  // The watchdog: health NOT_SERVING while a job or parse is stalled past stall_seconds.
  void watch();
  std::thread watchdog_;
  std::mutex watchdog_mutex_;
  std::condition_variable watchdog_wake_;
  bool watchdog_stop_ = false;
  bool stalled_ = false;
  // Last, so it is destroyed first: its connection threads read auth_ and serving_.
  std::unique_ptr<MetricsEndpoint> exposer_;
};

}  // namespace meshattn::server
