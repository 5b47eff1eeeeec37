#include "server/meshattn_server.h"

#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/health_check_service_interface.h>
#include <grpcpp/security/server_credentials.h>
#include <grpcpp/server_builder.h>
#include <prometheus/registry.h>

#include <csignal>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <sstream>
#include <thread>

#include "absl/strings/str_cat.h"
#include "server/structured_log.h"
#include "worker/geometry/kernel_path.h"
#include "worker/runtime/process_setup.h"
#include "worker/tasks/model_registry.h"

namespace meshattn::server {

namespace {

// Peak resident set of this process (VmHWM), for the stop log; 0 when unknown.
int64_t peakResidentBytes() {
  std::ifstream in("/proc/self/status");
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("VmHWM:", 0) == 0) return std::stoll(line.substr(6)) * 1024;
  }
  return 0;
}

absl::StatusOr<std::string> readPem(const std::string& path, const char* what) {
  std::ifstream in(path);
  if (!in) return absl::NotFoundError(absl::StrCat("cannot read the ", what, " file ", path));
  std::stringstream s;
  s << in.rdbuf();
  if (s.str().find("-----BEGIN") == std::string::npos) {
    return absl::InvalidArgumentError(absl::StrCat(path, " is not a PEM file (", what, ")"));
  }
  return s.str();
}

absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> credentials(const ServerConfig& c) {
  if (c.tls_cert.empty()) return grpc::InsecureServerCredentials();
  grpc::SslServerCredentialsOptions o;
  absl::StatusOr<std::string> cert = readPem(c.tls_cert, "TLS certificate");
  if (!cert.ok()) return cert.status();
  absl::StatusOr<std::string> key = readPem(c.tls_key, "TLS key");
  if (!key.ok()) return key.status();
  o.pem_key_cert_pairs.push_back({*key, *cert});
  if (!c.tls_client_ca.empty()) {
    absl::StatusOr<std::string> ca = readPem(c.tls_client_ca, "client CA");
    if (!ca.ok()) return ca.status();
    o.pem_root_certs = *ca;
    o.client_certificate_request = GRPC_SSL_REQUEST_AND_REQUIRE_CLIENT_CERTIFICATE_AND_VERIFY;
  }
  return grpc::SslServerCredentials(o);
}

}  // namespace

absl::StatusOr<std::unique_ptr<MeshattnServer>> MeshattnServer::start(const ServerConfig& config) {
  std::unique_ptr<MeshattnServer> s(new MeshattnServer());
  s->config_ = config;
  s->registry_ = std::make_shared<prometheus::Registry>();
  s->metrics_ = std::make_unique<ServiceMetrics>(*s->registry_);
  if (!config.metrics_listen.empty()) {
    absl::StatusOr<std::unique_ptr<MetricsEndpoint>> endpoint = MetricsEndpoint::start(config.metrics_listen);
    if (!endpoint.ok()) return endpoint.status();
    s->exposer_ = *std::move(endpoint);
    s->exposer_->add(s->registry_);
  }
  if (!config.auth_tokens_file.empty()) {
    absl::StatusOr<std::vector<std::string>> tokens = readTokens(config.auth_tokens_file);
    if (!tokens.ok()) return tokens.status();
    s->auth_ = std::make_unique<BearerAuth>(*tokens);
    if (s->exposer_) s->exposer_->setAuth(s->auth_.get());  // /metrics takes the same tokens as gRPC
  }
  if (s->exposer_) {
    s->exposer_->setReadiness([raw = s.get()] {
      std::lock_guard<std::mutex> lock(raw->watchdog_mutex_);
      return raw->serving_.load() && !raw->stalled_;
    });
  }
  s->grpc_service_ = std::make_unique<GrpcService>(s->auth_.get(), s->metrics_.get());

  absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> creds = credentials(config);
  if (!creds.ok()) return creds.status();
  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  builder.AddListeningPort(config.listen, *creds, &s->port_);
  builder.RegisterService(s->grpc_service_.get());
  // The Open Inference Protocol on the same port, over the same service (open_inference_service.h).
  s->open_inference_ = std::make_unique<OpenInferenceService>(*s->grpc_service_);
  builder.RegisterService(s->open_inference_.get());
  builder.SetMaxReceiveMessageSize(int(config.max_receive_message_bytes));
  if (config.max_connection_age_seconds > 0) {
    // Clients reconnect (through the balancer) after this long, so new replicas receive traffic;
    // calls in flight get a grace of the same length to finish.
    builder.AddChannelArgument(GRPC_ARG_MAX_CONNECTION_AGE_MS, int(config.max_connection_age_seconds * 1000));
    builder.AddChannelArgument(GRPC_ARG_MAX_CONNECTION_AGE_GRACE_MS, int(config.max_connection_age_seconds * 1000));
  }
  s->server_ = builder.BuildAndStart();
  if (!s->server_ || s->port_ == 0) return absl::UnavailableError(absl::StrCat("cannot listen on ", config.listen));
  auto* health = s->server_->GetHealthCheckService();
  health->SetServingStatus("", false);
  health->SetServingStatus("meshattn.v1.MeshAttn", false);
  logEvent(LogLevel::kInfo, "listening",
           {{"address", config.listen},
            {"port", s->port_},
            {"tls", !config.tls_cert.empty()},
            {"mtls", !config.tls_client_ca.empty()},
            {"auth", s->auth_ != nullptr},
            {"metrics", config.metrics_listen},
            {"metrics_port", s->exposer_ ? s->exposer_->port() : 0}});
  return s;
}

MeshattnServer::~MeshattnServer() { stop(); }

int MeshattnServer::metricsPort() const { return exposer_ ? exposer_->port() : 0; }

absl::Status MeshattnServer::loadAndServe() {
  absl::StatusOr<std::unique_ptr<tasks::ModelRegistry>> loaded = tasks::ModelRegistry::load(config_.models);
  if (!loaded.ok()) return loaded.status();
  return serve(*std::move(loaded));
}

absl::Status MeshattnServer::serve(std::unique_ptr<tasks::ModelRegistry> models) {
  for (const auto& m : models->models()) {
    logEvent(LogLevel::kInfo, "model_loaded",
             {{"model", m->qualifiedName()},
              {"task", tasks::toString(m->card.task)},
              {"architecture", m->architecture()},
              {"parameters", m->parameters}});
  }
  absl::StatusOr<std::unique_ptr<InferenceService>> service =
      InferenceService::create(config_.service, std::move(models), metrics_.get());
  if (!service.ok()) return service.status();
  service_ = *std::move(service);
  cache_collector_ = std::make_shared<OperatorCacheCollector>(service_->operatorCache());
  if (exposer_) exposer_->add(cache_collector_);
  grpc_service_->attach(service_.get());
  auto* health = server_->GetHealthCheckService();
  health->SetServingStatus("", true);
  health->SetServingStatus("meshattn.v1.MeshAttn", true);
  serving_ = true;
  if (config_.stall_seconds > 0) watchdog_ = std::thread([this] { watch(); });
  logEvent(LogLevel::kInfo, "serving",
           {{"workers", config_.service.workers},
            {"threads_per_worker", service_->threadsPerWorker()},  // each job's share when all run
            {"kernels", geometry::kernelPathName(geometry::kernelPath())},
            {"queue_capacity", config_.service.queue_capacity},
            {"meshes_stored", service_->meshStore().size()},
            {"models", service_->models().models().size()}});
  return absl::OkStatus();
}

void MeshattnServer::watch() {
  // Sampled four times per stall time (at most once a second), so a stall is seen within 1.25x.
  const auto period = std::chrono::duration<double>(std::min(1.0, config_.stall_seconds / 4));
  std::unique_lock<std::mutex> lock(watchdog_mutex_);
  while (!watchdog_stop_) {
    watchdog_wake_.wait_for(lock, period);
    if (watchdog_stop_) break;
    const double stall = service_->longestStallSeconds();
    const bool stalled = stall > config_.stall_seconds;
    if (stalled == stalled_) continue;
    stalled_ = stalled;
    auto* health = server_->GetHealthCheckService();
    health->SetServingStatus("", !stalled);
    health->SetServingStatus("meshattn.v1.MeshAttn", !stalled);
    logEvent(stalled ? LogLevel::kError : LogLevel::kInfo, stalled ? "stalled" : "recovered",
             {{"seconds_since_check_point", stall}, {"stall_seconds", config_.stall_seconds}});
  }
}

void MeshattnServer::stop() {
  if (stopped_ || !server_) return;
  stopped_ = true;
  serving_ = false;
  if (watchdog_.joinable()) {
    {
      std::lock_guard<std::mutex> lock(watchdog_mutex_);
      watchdog_stop_ = true;
    }
    watchdog_wake_.notify_all();
    watchdog_.join();
  }
  auto* health = server_->GetHealthCheckService();
  health->SetServingStatus("", false);
  health->SetServingStatus("meshattn.v1.MeshAttn", false);
  logEvent(LogLevel::kInfo, "draining", {{"grace_seconds", config_.grace_seconds}});
  if (config_.drain_delay_seconds > 0) {
    std::this_thread::sleep_for(std::chrono::duration<double>(config_.drain_delay_seconds));
  }
  const auto grace = std::chrono::milliseconds(int64_t(config_.grace_seconds * 1000));
  std::thread drainer;
  if (service_) drainer = std::thread([this, grace] { service_->drain(grace); });
  server_->Shutdown(std::chrono::system_clock::now() + grace + std::chrono::seconds(2));
  if (drainer.joinable()) drainer.join();
  server_->Wait();
  logEvent(
      LogLevel::kInfo, "stopped",
      {{"peak_resident_bytes", peakResidentBytes()}, {"abandoned_jobs", service_ ? service_->abandonedJobs() : 0}});
}

int runServerProcess(ServerConfig config) {
  // SIGTERM / SIGINT are taken by this thread's sigwait (blocked before any thread starts).
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);

  runtime::ProcessOptions process;
  process.threads = config.service.thread_budget;
  config.service.thread_budget = runtime::configureProcess(process);

  absl::StatusOr<std::unique_ptr<MeshattnServer>> server = MeshattnServer::start(config);
  if (!server.ok()) {
    logEvent(LogLevel::kError, "start_failed", {{"error", std::string(server.status().message())}});
    return 1;
  }
  if (absl::Status s = (*server)->loadAndServe(); !s.ok()) {
    logEvent(LogLevel::kError, "load_failed", {{"error", std::string(s.message())}});
    (*server)->stop();
    return 1;
  }
  int signal = 0;
  sigwait(&signals, &signal);
  logEvent(LogLevel::kInfo, "signal", {{"signal", signal == SIGTERM ? "SIGTERM" : "SIGINT"}});
  (*server)->stop();
  if ((*server)->abandonedJobs() > 0) {
    // A stuck worker thread would never let the service's destructor return: end the process
    // now (the drain is over and the logs are written).
    std::cerr.flush();
    std::_Exit(0);
  }
  return 0;
}

}  // namespace meshattn::server
