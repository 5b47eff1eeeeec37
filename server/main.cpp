// meshattn-server: the gRPC inference service. See server_config.h for the settings.
#include <csignal>
#include <cstdlib>
#include <iostream>
#include <thread>

#include "server/meshattn_server.h"
#include "server/structured_log.h"
#include "worker/runtime/process_setup.h"

int main(int argc, char** argv) {
  using namespace meshattn::server;
  std::vector<std::string> args(argv + 1, argv + argc);
  for (const std::string& a : args) {
    if (a == "--help" || a == "-h") {
      std::cout << serverConfigUsage();
      return 0;
    }
  }
  absl::StatusOr<ServerConfig> config = parseServerConfig(args);
  if (!config.ok()) {
    std::cerr << "meshattn-server: " << config.status().message() << "\n" << serverConfigUsage();
    return 2;
  }
  if (config->check_config) {
    std::cout << "meshattn-server: configuration OK: listen " << config->listen << ", metrics "
              << (config->metrics_listen.empty() ? "off" : config->metrics_listen) << ", models " << config->models
              << ", data " << config->service.data_directory << ", " << config->service.workers << " worker(s), queue "
              << config->service.queue_capacity << (config->tls_cert.empty() ? "" : ", TLS")
              << (config->auth_tokens_file.empty() ? "" : ", bearer auth") << "\n";
    return 0;
  }
  // SIGTERM / SIGINT are taken by a waiting thread (blocked here, before any thread starts).
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);

  meshattn::runtime::ProcessOptions process;
  process.threads = config->service.thread_budget;
  config->service.thread_budget = meshattn::runtime::configureProcess(process);

  absl::StatusOr<std::unique_ptr<MeshattnServer>> server = MeshattnServer::start(*config);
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
