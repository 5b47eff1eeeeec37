#include "tests/service_fixture.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "worker/tasks/model_registry.h"

namespace meshattn::testing {

namespace fs = std::filesystem;

void writeTestModels(const std::string& folder) {
  torch::manual_seed(3);
  auto save = [&](const char* name, tasks::ModelTask task, const nn::ModelConfig& c) {
    nn::MeshModel model(c);
    tasks::ModelCard card;
    card.name = name;
    card.version = "1";
    card.task = task;
    card.package = std::string(name) + ".meshattn";
    card.description = "test model (untrained)";
    card.metrics["test_metric"] = 1.5;
    ASSERT_TRUE(tasks::saveModelWithCard(folder, card, model).ok());
  };
  nn::ModelConfig signals;
  signals.width = 16;
  signals.blocks = 2;
  signals.self_attention_blocks = {1};
  signals.out_channels = 8;
  save(kSignalsModel, tasks::ModelTask::kSignals, signals);
  nn::ModelConfig hks;
  hks.width = 16;
  hks.blocks = 1;
  hks.out_channels = 16;
  save(kHksModel, tasks::ModelTask::kHks, hks);
  nn::ModelConfig deform;
  deform.width = 16;
  deform.blocks = 2;
  deform.cross_attention_blocks = {0};
  deform.pose_joints = kDeformPoseLength / 3;
  deform.token_channels = 16;
  deform.cross_attention_width = 16;
  deform.head = nn::HeadType::kNjf;
  save(kDeformModel, tasks::ModelTask::kDeform, deform);
}

server::ServerConfig testConfig(const std::string& dir) {
  server::ServerConfig c;
  c.listen = "127.0.0.1:0";
  c.metrics_listen = "127.0.0.1:0";
  c.models = dir + "/models";
  c.service.data_directory = dir + "/data";
  c.service.workers = 1;
  c.service.thread_budget = 2;
  c.grace_seconds = 5;
  return c;
}

RunningServer startServer(const server::ServerConfig& config, client::ClientOptions client_options) {
  RunningServer r;
  std::filesystem::create_directories(config.models);  // may stay empty
  absl::StatusOr<std::unique_ptr<server::MeshattnServer>> s = server::MeshattnServer::start(config);
  EXPECT_TRUE(s.ok()) << s.status();
  if (!s.ok()) return r;
  r.server = *std::move(s);
  const absl::Status loaded = r.server->loadAndServe();
  EXPECT_TRUE(loaded.ok()) << loaded;
  r.target = "127.0.0.1:" + std::to_string(r.server->port());
  client_options.target = r.target;
  absl::StatusOr<std::unique_ptr<client::Client>> c = client::Client::connect(client_options);
  EXPECT_TRUE(c.ok()) << c.status();
  if (c.ok()) r.client = *std::move(c);
  return r;
}

std::string readFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

}  // namespace meshattn::testing
