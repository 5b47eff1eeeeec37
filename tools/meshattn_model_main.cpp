// meshattn-model: creates and inspects model packages with their cards.
//
//   meshattn-model init --config CONFIG.json --name NAME --task signals|hks|deform --out DIR
//                       [--version V] [--description TEXT] [--default] [--seed S]
//       a freshly initialised (untrained) model, for the service tests' plumbing and for trying a
//       new config before training it;
//   meshattn-model show DIR      lists the cards in DIR as the server would load them.
#include <torch/torch.h>

#include <fstream>
#include <iostream>
#include <optional>
#include <sstream>

#include "tools/command_line.h"
#include "worker/tasks/model_registry.h"

namespace {

using namespace meshattn;

struct InitOptions {
  std::string config, name, task, out, version = "0", description = "untrained: freshly initialised weights";
  bool is_default = false;
  int64_t seed = 0;
};

int fail(const std::string& message) {
  std::cerr << "meshattn-model: " << message << "\n";
  return 1;
}

int show(const std::string& folder) {
  absl::StatusOr<std::unique_ptr<tasks::ModelRegistry>> r = tasks::ModelRegistry::load(folder);
  if (!r.ok()) return fail(std::string(r.status().message()));
  for (const auto& m : (*r)->models()) {
    std::cout << m->qualifiedName() << "  task " << tasks::toString(m->card.task) << "  " << m->architecture() << "  "
              << m->parameters << " parameters" << ((*r)->isDefault(*m) ? "  default" : "") << "\n";
  }
  return 0;
}

int init(const InitOptions& o) {
  std::ifstream in(o.config);
  if (!in) return fail("cannot read " + o.config);
  std::stringstream text;
  text << in.rdbuf();
  absl::StatusOr<nn::ModelConfig> config = nn::parseModelConfig(text.str());
  absl::StatusOr<tasks::ModelTask> task = tasks::parseModelTask(o.task);
  for (const absl::Status& s : {config.status(), task.status()}) {
    if (!s.ok()) return fail(std::string(s.message()));
  }
  torch::manual_seed(uint64_t(o.seed));
  nn::MeshModel model(*config);
  tasks::ModelCard card;
  card.name = o.name;
  card.version = o.version;
  card.task = *task;
  card.package = card.name + ".meshattn";
  card.is_default = o.is_default;
  card.description = o.description;
  if (absl::Status s = tasks::saveModelWithCard(o.out, card, model); !s.ok()) return fail(std::string(s.message()));
  std::cout << o.out << "/" << card.package << "\n";
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  InitOptions o;
  tools::CommandLine cl(
      "meshattn-model", "init --config CONFIG.json --name NAME --task TASK --out DIR [options] | show DIR",
      "Creates (init: freshly initialised weights) and lists (show) model packages with their cards.");
  cl.option("config", &o.config, "init: the model config (JSON)");
  cl.option("name", &o.name, "init: the model's name");
  cl.option("task", &o.task, "init: signals, hks or deform");
  cl.option("out", &o.out, "init: the folder to write the package and card to");
  cl.option("version", &o.version, "init: the model's version");
  cl.option("description", &o.description, "init: the card's description");
  cl.flag("default", &o.is_default, "init: the default model of its task");
  cl.option("seed", &o.seed, "init: the random seed of the weights");
  if (std::optional<int> exit = cl.parseOrExit(argc, argv)) return *exit;
  const std::vector<std::string>& p = cl.positional();
  if (p.size() == 2 && p[0] == "show") return show(p[1]);
  if (p.size() == 1 && p[0] == "init" && !o.config.empty() && !o.name.empty() && !o.task.empty() && !o.out.empty()) {
    return init(o);
  }
  std::cerr << cl.usage();
  return 2;
}
