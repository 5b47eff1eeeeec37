#include "server/metrics_endpoint.h"

#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <prometheus/counter.h>
#include <prometheus/registry.h>
#include <sys/socket.h>
#include <unistd.h>

#include <string>
#include <vector>

#include "server/bearer_auth.h"

namespace meshattn::server {
namespace {

int connectTo(int port) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(uint16_t(port));
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  EXPECT_EQ(::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr), 0);
  return fd;
}

// One request, the whole answer (the server closes the connection).
std::string get(int port, const std::string& path, const std::string& headers = "") {
  const int fd = connectTo(port);
  const std::string request = "GET " + path + " HTTP/1.1\r\nHost: x\r\n" + headers + "\r\n";
  ::send(fd, request.data(), request.size(), MSG_NOSIGNAL);
  std::string answer;
  char buf[4096];
  for (ssize_t n; (n = ::recv(fd, buf, sizeof buf, 0)) > 0;) answer.append(buf, size_t(n));
  ::close(fd);
  return answer;
}

std::unique_ptr<MetricsEndpoint> startEndpoint(std::shared_ptr<prometheus::Registry> registry,
                                               MetricsEndpointOptions options = {}) {
  absl::StatusOr<std::unique_ptr<MetricsEndpoint>> e = MetricsEndpoint::start("127.0.0.1:0", options);
  EXPECT_TRUE(e.ok()) << e.status();
  (*e)->add(registry);
  return *std::move(e);
}

TEST(MetricsEndpoint, ServesMetricsHealthAndReadiness) {
  auto registry = std::make_shared<prometheus::Registry>();
  prometheus::BuildCounter()
      .Name("meshattn_test_total")
      .Help("a test counter")
      .Register(*registry)
      .Add({})
      .Increment(3);
  auto e = startEndpoint(registry);
  const std::string metrics = get(e->port(), "/metrics");
  EXPECT_EQ(metrics.rfind("HTTP/1.1 200 OK", 0), 0u) << metrics;
  EXPECT_NE(metrics.find("meshattn_test_total 3"), std::string::npos) << metrics;
  EXPECT_EQ(get(e->port(), "/healthz").rfind("HTTP/1.1 200 OK", 0), 0u);
  EXPECT_EQ(get(e->port(), "/readyz").rfind("HTTP/1.1 503", 0), 0u);  // no readiness yet
  bool ready = false;
  e->setReadiness([&] { return ready; });
  EXPECT_EQ(get(e->port(), "/readyz").rfind("HTTP/1.1 503", 0), 0u);
  ready = true;
  EXPECT_EQ(get(e->port(), "/readyz").rfind("HTTP/1.1 200 OK", 0), 0u);
  EXPECT_EQ(get(e->port(), "/nothing").rfind("HTTP/1.1 404", 0), 0u);
}

TEST(MetricsEndpoint, MetricsTakeTheBearerTokenWhenAuthIsOn) {
  auto registry = std::make_shared<prometheus::Registry>();
  auto e = startEndpoint(registry);
  const BearerAuth auth({"s3cret"});
  e->setAuth(&auth);
  EXPECT_EQ(get(e->port(), "/metrics").rfind("HTTP/1.1 401", 0), 0u);
  EXPECT_EQ(get(e->port(), "/metrics", "Authorization: Bearer wrong\r\n").rfind("HTTP/1.1 401", 0), 0u);
  EXPECT_EQ(get(e->port(), "/metrics", "authorization: Bearer s3cret\r\n").rfind("HTTP/1.1 200 OK", 0), 0u);
  EXPECT_EQ(get(e->port(), "/healthz").rfind("HTTP/1.1 200 OK", 0), 0u);  // probes stay open
}

TEST(MetricsEndpoint, StalledClientsDelayNobodyAndAreBounded) {
  auto registry = std::make_shared<prometheus::Registry>();
  MetricsEndpointOptions o;
  o.max_connections = 2;
  o.read_seconds = 30;  // longer than the test: the stalled clients are still held when it ends
  auto e = startEndpoint(registry, o);
  auto waitForActive = [&](int n) {
    for (int i = 0; i < 500 && e->activeConnections() != n; ++i) ::usleep(10 * 1000);
    return e->activeConnections();
  };
  // One client connects and sends nothing; another scrape is answered meanwhile.
  const int stalled = connectTo(e->port());
  ASSERT_EQ(waitForActive(1), 1);
  EXPECT_EQ(get(e->port(), "/metrics").rfind("HTTP/1.1 200 OK", 0), 0u);
  // With both connection slots held by stalled clients, a third is refused at once, not queued.
  ASSERT_EQ(waitForActive(1), 1);  // the scrape's thread has ended
  const int stalled2 = connectTo(e->port());
  ASSERT_EQ(waitForActive(2), 2);
  EXPECT_EQ(get(e->port(), "/metrics").rfind("HTTP/1.1 503", 0), 0u);
  ::close(stalled);
  ::close(stalled2);  // their threads see the close and end; the destructor waits for them
}

}  // namespace
}  // namespace meshattn::server
