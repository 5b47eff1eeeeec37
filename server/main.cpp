// meshattn-server: the gRPC inference service. See server_config.h for the settings.
#include <csignal>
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
  return 0;
}
