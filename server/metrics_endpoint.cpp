#include "server/metrics_endpoint.h"

#include <arpa/inet.h>
#include <netdb.h>
#include <netinet/in.h>
#include <poll.h>
#include <prometheus/text_serializer.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstring>

#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "server/bearer_auth.h"

namespace meshattn::server {

absl::StatusOr<std::unique_ptr<MetricsEndpoint>> MetricsEndpoint::start(const std::string& address,
                                                                        MetricsEndpointOptions options) {
  const size_t colon = address.rfind(':');
  std::string host = colon == std::string::npos ? "0.0.0.0" : address.substr(0, colon);
  int port = 0;
  if (!absl::SimpleAtoi(colon == std::string::npos ? address : address.substr(colon + 1), &port) || port < 0 ||
      port > 65535) {
    return absl::InvalidArgumentError(absl::StrCat("metrics address \"", address, "\" is not host:port"));
  }
  if (host.empty() || host == "*") host = "0.0.0.0";
  addrinfo hints{};
  hints.ai_family = AF_INET;
  hints.ai_socktype = SOCK_STREAM;
  addrinfo* res = nullptr;
  if (getaddrinfo(host.c_str(), nullptr, &hints, &res) != 0 || res == nullptr) {
    return absl::InvalidArgumentError(absl::StrCat("metrics address: cannot resolve \"", host, "\""));
  }
  sockaddr_in addr = *reinterpret_cast<sockaddr_in*>(res->ai_addr);
  freeaddrinfo(res);
  addr.sin_port = htons(uint16_t(port));
  std::unique_ptr<MetricsEndpoint> e(new MetricsEndpoint());
  e->options_ = options;
  e->socket_ = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  const int one = 1;
  setsockopt(e->socket_, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
  if (e->socket_ < 0 || ::bind(e->socket_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0 ||
      ::listen(e->socket_, 16) != 0) {
    return absl::UnavailableError(absl::StrCat("cannot serve metrics on ", address, ": ", std::strerror(errno)));
  }
  socklen_t len = sizeof addr;
  getsockname(e->socket_, reinterpret_cast<sockaddr*>(&addr), &len);
  e->port_ = ntohs(addr.sin_port);
  e->thread_ = std::thread([raw = e.get()] { raw->loop(); });
  return e;
}

MetricsEndpoint::~MetricsEndpoint() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
  // Connection threads end within their read and write deadlines.
  std::unique_lock<std::mutex> lock(mutex_);
  idle_.wait(lock, [this] { return active_ == 0; });
  if (socket_ >= 0) ::close(socket_);
}

int MetricsEndpoint::activeConnections() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return active_;
}

void MetricsEndpoint::setReadiness(std::function<bool()> ready) {
  std::lock_guard<std::mutex> lock(mutex_);
  ready_ = std::move(ready);
}

void MetricsEndpoint::add(std::weak_ptr<prometheus::Collectable> c) {
  std::lock_guard<std::mutex> lock(mutex_);
  collectables_.push_back(std::move(c));
}

std::string MetricsEndpoint::render() const {
  std::vector<prometheus::MetricFamily> families;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    for (const auto& weak : collectables_) {
      if (auto c = weak.lock()) {
        std::vector<prometheus::MetricFamily> f = c->Collect();
        families.insert(families.end(), std::make_move_iterator(f.begin()), std::make_move_iterator(f.end()));
      }
    }
  }
  return prometheus::TextSerializer().Serialize(families);
}

namespace {

using Clock = std::chrono::steady_clock;

int millisecondsLeft(Clock::time_point deadline) {
  return static_cast<int>(
      std::max<int64_t>(0, std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now()).count()));
}

// Reads until the end of the request head, 16 KiB, the peer's close or the deadline.
std::string readRequest(int client, Clock::time_point deadline) {
  std::string request;
  char buf[2048];
  while (request.find("\r\n\r\n") == std::string::npos && request.size() < 16384) {
    pollfd p{client, POLLIN, 0};
    if (::poll(&p, 1, millisecondsLeft(deadline)) <= 0) break;
    const ssize_t n = ::recv(client, buf, sizeof buf, MSG_DONTWAIT);
    if (n <= 0) break;
    request.append(buf, size_t(n));
  }
  return request;
}

void writeAll(int client, const std::string& response, Clock::time_point deadline) {
  size_t sent = 0;
  while (sent < response.size()) {
    pollfd p{client, POLLOUT, 0};
    if (::poll(&p, 1, millisecondsLeft(deadline)) <= 0) return;
    const ssize_t n = ::send(client, response.data() + sent, response.size() - sent, MSG_NOSIGNAL | MSG_DONTWAIT);
    if (n <= 0 && errno != EAGAIN) return;
    if (n > 0) sent += size_t(n);
  }
}

std::string httpResponse(const std::string& status, const std::string& body) {
  return absl::StrCat("HTTP/1.1 ", status, "\r\nContent-Type: text/plain; version=0.0.4; charset=utf-8",
                      "\r\nContent-Length: ", body.size(), "\r\nConnection: close\r\n\r\n", body);
}

// The value of the request's Authorization header, or empty.
std::string authorizationOf(const std::string& request) {
  size_t line = request.find("\r\n");
  while (line != std::string::npos && line + 2 < request.size()) {
    const size_t end = request.find("\r\n", line + 2);
    if (end == std::string::npos) break;
    const std::string header = request.substr(line + 2, end - line - 2);
    const size_t colon = header.find(':');
    if (colon != std::string::npos && absl::EqualsIgnoreCase(header.substr(0, colon), "authorization")) {
      return std::string(absl::StripAsciiWhitespace(header.substr(colon + 1)));
    }
    line = end;
  }
  return "";
}

}  // namespace

std::string MetricsEndpoint::answer(const std::string& request) {
  auto is = [&](const char* path) {
    const std::string prefix = absl::StrCat("GET ", path);
    return request.rfind(prefix, 0) == 0 &&
           (request.size() == prefix.size() || request[prefix.size()] == ' ' || request[prefix.size()] == '?');
  };
  if (is("/healthz")) return httpResponse("200 OK", "ok\n");
  if (is("/readyz")) {
    std::function<bool()> ready;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      ready = ready_;
    }
    return ready && ready() ? httpResponse("200 OK", "ready\n")
                            : httpResponse("503 Service Unavailable", "not ready\n");
  }
  if (is("/metrics") || is("/")) {
    if (const BearerAuth* auth = auth_.load()) {
      const absl::Status s = auth->checkHeader(authorizationOf(request));
      if (!s.ok()) return httpResponse("401 Unauthorized", absl::StrCat(s.message(), "\n"));
    }
    return httpResponse("200 OK", render());
  }
  if (request.rfind("GET ", 0) == 0)
    return httpResponse("404 Not Found", "/metrics, /healthz and /readyz are served here\n");
  return httpResponse("405 Method Not Allowed", "GET /metrics\n");
}

void MetricsEndpoint::serve(int client) {
  const Clock::time_point start = Clock::now();
  const auto seconds = [](double s) {
    return std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(s));
  };
  const std::string request = readRequest(client, start + seconds(options_.read_seconds));
  std::string response;
  try {
    response = answer(request);
  } catch (const std::exception& e) {  // nothing may escape a connection thread
    response = httpResponse("500 Internal Server Error", absl::StrCat(e.what(), "\n"));
  }
  writeAll(client, response, Clock::now() + seconds(options_.write_seconds));
  ::close(client);
}

void MetricsEndpoint::loop() {
  while (!stop_) {
    pollfd p{socket_, POLLIN, 0};
    if (::poll(&p, 1, 100) <= 0) continue;
    const int client = ::accept4(socket_, nullptr, nullptr, SOCK_CLOEXEC);
    if (client < 0) continue;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (active_ >= options_.max_connections) {
        const std::string busy = httpResponse("503 Service Unavailable", "too many metrics connections\n");
        ::send(client, busy.data(), busy.size(), MSG_NOSIGNAL | MSG_DONTWAIT);
        ::close(client);
        continue;
      }
      ++active_;
    }
    std::thread([this, client] {
      serve(client);
      std::lock_guard<std::mutex> lock(mutex_);
      --active_;
      idle_.notify_all();
    }).detach();
  }
}

}  // namespace meshattn::server
