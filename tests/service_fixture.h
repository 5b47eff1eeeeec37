// Service fixture: small models built in the test (fast to load, independent of the bundled ones), a server started
// in-process on a loopback port with a temporary data folder, and a C++ client connected to it.
#pragma once

#include <functional>
#include <memory>
#include <string>

#include "client/meshattn_client.h"
#include "server/meshattn_server.h"
#include "tests/scratch_directory.h"

namespace meshattn::testing {

// Names of the models writeTestModels creates.
inline constexpr char kSignalsModel[] = "test-signals";  // PoissonNet+SA, 8 output channels
inline constexpr char kHksModel[] = "test-hks";          // PoissonNet, 16 output channels
inline constexpr char kDeformModel[] = "test-deform";    // PoissonNet+CA, NJF head, 2 joints
inline constexpr int kDeformPoseLength = 6;

// Writes the three models with their cards into `folder`.
void writeTestModels(const std::string& folder);

// Loopback ports chosen by the OS, models in dir/models, data in dir/data, 1 worker.
server::ServerConfig testConfig(const std::string& dir);

struct RunningServer {
  std::unique_ptr<server::MeshattnServer> server;
  std::unique_ptr<client::Client> client;
  std::string target;
};

// Starts (and loads the models of) a server; `client_options` adjusts the client (token, TLS).
RunningServer startServer(const server::ServerConfig& config, client::ClientOptions client_options = {});

std::string readFile(const std::string& path);

}  // namespace meshattn::testing
