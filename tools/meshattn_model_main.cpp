// meshattn-model: creates and inspects model packages with their cards.
//
//   meshattn-model init --config CONFIG.json --name NAME --task signals|hks|deform --out DIR
//                       [--version V] [--description TEXT] [--default] [--seed S]
//       a freshly initialised (untrained) model: the starting point of meshattn-train, and the
//       plumbing models of the service tests and of the demo until trained models are bundled;
//   meshattn-model show DIR      lists the cards in DIR as the server would load them.
#include <torch/torch.h>

#include <fstream>
#include <iostream>
#include <map>
#include <sstream>

#include "absl/strings/numbers.h"
#include "worker/tasks/model_registry.h"

namespace {

int usage() {
  std::cerr << "usage: meshattn-model init --config CONFIG.json --name NAME --task signals|hks|deform --out DIR\n"
               "                          [--version V] [--description TEXT] [--default] [--seed S]\n"
               "       meshattn-model show DIR\n";
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  using namespace meshattn;
  if (argc < 3) return usage();
  const std::string cmd = argv[1];
  if (cmd == "show") {
    absl::StatusOr<std::unique_ptr<tasks::ModelRegistry>> r = tasks::ModelRegistry::load(argv[2]);
    if (!r.ok()) {
      std::cerr << "meshattn-model: " << r.status().message() << "\n";
      return 1;
    }
    for (const auto& m : (*r)->models()) {
      std::cout << m->qualifiedName() << "  task " << tasks::toString(m->card.task) << "  " << m->architecture() << "  "
                << m->parameters << " parameters" << ((*r)->isDefault(*m) ? "  default" : "") << "\n";
    }
    return 0;
  }
  if (cmd != "init") return usage();
  std::map<std::string, std::string> opt;
  for (int i = 2; i < argc; ++i) {
    std::string k = argv[i];
    if (k.rfind("--", 0) != 0) return usage();
    k = k.substr(2);
    if (k == "default") {
      opt[k] = "true";
    } else if (i + 1 < argc) {
      opt[k] = argv[++i];
    } else {
      return usage();
    }
  }
  for (const char* required : {"config", "name", "task", "out"}) {
    if (!opt.count(required)) return usage();
  }
  std::ifstream in(opt["config"]);
  if (!in) {
    std::cerr << "meshattn-model: cannot read " << opt["config"] << "\n";
    return 1;
  }
  std::stringstream text;
  text << in.rdbuf();
  absl::StatusOr<nn::ModelConfig> config = nn::parseModelConfig(text.str());
  absl::StatusOr<tasks::ModelTask> task = tasks::parseModelTask(opt["task"]);
  for (const absl::Status& s : {config.status(), task.status()}) {
    if (!s.ok()) {
      std::cerr << "meshattn-model: " << s.message() << "\n";
      return 1;
    }
  }
  int64_t seed = 0;
  if (opt.count("seed") && !absl::SimpleAtoi(opt["seed"], &seed)) return usage();
  torch::manual_seed(uint64_t(seed));
  nn::MeshModel model(*config);
  tasks::ModelCard card;
  card.name = opt["name"];
  card.version = opt.count("version") ? opt["version"] : "0";
  card.task = *task;
  card.package = card.name + ".meshattn";
  card.is_default = opt.count("default") > 0;
  card.description = opt.count("description") ? opt["description"] : "untrained: freshly initialised weights";
  if (absl::Status s = tasks::saveModelWithCard(opt["out"], card, model); !s.ok()) {
    std::cerr << "meshattn-model: " << s.message() << "\n";
    return 1;
  }
  std::cout << opt["out"] << "/" << card.package << "\n";
  return 0;
}
