// MetricsEndpoint: the HTTP port beside gRPC. Serves
//   GET /metrics   the Prometheus text exposition of the registered collectables (with a bearer
//                  token when the server's auth is on, the same tokens as gRPC)
//   GET /healthz   200 while the process runs (liveness)
//   GET /readyz    200 while the server takes requests, 503 otherwise (readiness; the probe of an
//                  HTTP proxy or of Kubernetes when gRPC is behind TLS)
//
// prometheus-cpp's own Exposer runs on civetweb, whose Debian build creates its threads with a
// fixed 100 KiB stack; with LibTorch loaded the static TLS alone is larger than that, so
// pthread_create fails with EINVAL and the Exposer cannot start. This endpoint uses
// prometheus-cpp's collectables and TextSerializer with a plain accept loop instead. Each
// connection is served on its own thread, up to `max_connections` at once (more get 503 at
// once), with a deadline for reading the request and one for writing the answer, so a stalled
// client delays nobody else and holds nothing for long.
#pragma once

#include <prometheus/collectable.h>

#include <atomic>
#include <condition_variable>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "absl/status/statusor.h"

namespace meshattn::server {

class BearerAuth;

struct MetricsEndpointOptions {
  int max_connections = 8;     // served at once
  double read_seconds = 2.0;   // to receive the whole request head
  double write_seconds = 5.0;  // to send the whole answer
};

class MetricsEndpoint {
 public:
  // "host:port" (port 0: any free port). UNAVAILABLE naming the address if it cannot bind.
  static absl::StatusOr<std::unique_ptr<MetricsEndpoint>> start(const std::string& address,
                                                                MetricsEndpointOptions options = {});
  ~MetricsEndpoint();

  void add(std::weak_ptr<prometheus::Collectable> collectable);
  // Bearer tokens for /metrics (null or empty: open). Must outlive the endpoint.
  void setAuth(const BearerAuth* auth) { auth_.store(auth); }
  // What /readyz reports; unset: not ready.
  void setReadiness(std::function<bool()> ready);
  int port() const { return port_; }
  // Connections being served now.
  int activeConnections() const;
  // The exposition text a scrape returns.
  std::string render() const;

 private:
  MetricsEndpoint() = default;
  void loop();
  void serve(int client);
  std::string answer(const std::string& request);

  MetricsEndpointOptions options_;
  int socket_ = -1;
  int port_ = 0;
  std::atomic<bool> stop_{false};
  std::atomic<const BearerAuth*> auth_{nullptr};
  std::thread thread_;
  mutable std::mutex mutex_;
  std::vector<std::weak_ptr<prometheus::Collectable>> collectables_;
  std::function<bool()> ready_;
  std::condition_variable idle_;
  int active_ = 0;  // connections being served
};

}  // namespace meshattn::server
