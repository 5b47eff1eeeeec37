// MetricsEndpoint: serves the Prometheus text exposition of registered collectables over HTTP
// (GET /metrics) on its own port.
//
// prometheus-cpp's own Exposer runs on civetweb, whose Debian build creates its threads with a
// fixed 100 KiB stack; with LibTorch loaded the static TLS alone is larger than that, so
// pthread_create fails with EINVAL and the Exposer cannot start. This endpoint uses
// prometheus-cpp's collectables and TextSerializer with one plain accept loop instead (scrapes
// are rare and small).
#pragma once

#include <prometheus/collectable.h>

#include <atomic>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "absl/status/statusor.h"

namespace meshattn::server {

class MetricsEndpoint {
 public:
  // "host:port" (port 0: any free port). UNAVAILABLE naming the address if it cannot bind.
  static absl::StatusOr<std::unique_ptr<MetricsEndpoint>> start(const std::string& address);
  ~MetricsEndpoint();

  void add(std::weak_ptr<prometheus::Collectable> collectable);
  int port() const { return port_; }
  // The exposition text a scrape returns.
  std::string render() const;

 private:
  MetricsEndpoint() = default;
  void loop();

  int socket_ = -1;
  int port_ = 0;
  std::atomic<bool> stop_{false};
  std::thread thread_;
  mutable std::mutex mutex_;
  std::vector<std::weak_ptr<prometheus::Collectable>> collectables_;
};

}  // namespace meshattn::server
