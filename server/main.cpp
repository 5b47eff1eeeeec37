// meshattn-server: the gRPC inference service. See server_config.h for the settings
// (`meshattn-server --help` lists them) and meshattn_server.h for the life of the process.
#include <iostream>
#include <string>
#include <vector>

#include "server/meshattn_server.h"

int main(int argc, char** argv) {
  using namespace meshattn::server;
  const std::vector<std::string> args(argv + 1, argv + argc);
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
    std::cout << "meshattn-server: configuration OK: " << configSummary(*config) << "\n";
    return 0;
  }
  return runServerProcess(*std::move(config));
}
