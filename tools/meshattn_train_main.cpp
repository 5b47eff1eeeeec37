// meshattn-train: trains a model from a training config and writes it, with its model card, where
// the server loads models from (train/training_run.h: the protocol, the log and the checkpoint).
//
//   meshattn-train --task signals|deform|hks --config FILE
//                  [--out models/] [--data data/] [--cache data/cache/] [--work build/train/]
//                  [--resume] [--steps N] [--threads N]
//
// Prints a summary as JSON: name, parameters, throughput, validation and test metrics.
#include <ATen/Parallel.h>

#include <iostream>
#include <nlohmann/json.hpp>
#include <optional>

#include "tools/command_line.h"
#include "tools/progress_bar.h"
#include "train/training_run.h"
#include "worker/runtime/process_setup.h"

namespace {

using namespace meshattn;
using nlohmann::json;

struct Flags {
  train::TrainingRunOptions run;
  int steps = 0, threads = 0;
};

tools::CommandLine commandLine(Flags& f) {
  tools::CommandLine cl("meshattn-train", "--task signals|deform|hks --config FILE [options]",
                        "Trains a model from its training config; writes the package and its cards.");
  cl.option("task", &f.run.task, "the config's task (a guard against the wrong file)");
  cl.option("config", &f.run.config_path, "the training config (JSON)");
  cl.option("out", &f.run.out, "folder of the package and cards");
  cl.option("data", &f.run.data, "data folder");
  cl.option("cache", &f.run.cache, "dataset cache folder");
  cl.option("work", &f.run.work, "checkpoint and log folder");
  cl.flag("resume", &f.run.resume, "continue from the checkpoint");
  cl.option("steps", &f.steps, "training steps (overrides the config)");
  cl.option("threads", &f.threads, "threads (overrides the config; 0: every core)");
  return cl;
}

json summary(const train::TrainingRunResult& run) {
  const json r = json::parse(train::trainingRecordToJson(run.record));
  return {{"name", run.card.name},
          {"parameters", run.record.parameters},
          {"meshes_per_second", run.record.meshes_per_second},
          {"training_seconds", run.record.training_seconds},
          {"validation", r["validation_metrics"]},
          {"test", r["test_metrics"]}};
}

}  // namespace

int main(int argc, char** argv) {
  Flags f;
  tools::CommandLine cl = commandLine(f);
  if (std::optional<int> exit = cl.parseOrExit(argc, argv)) return *exit;
  if (f.run.task.empty() || f.run.config_path.empty() || !cl.positional().empty()) {
    std::cerr << cl.usage();
    return 2;
  }
  if (cl.has("steps")) f.run.steps = f.steps;
  if (cl.has("threads")) f.run.threads = f.threads;
  absl::StatusOr<train::TrainingConfig> config = train::loadTrainingRunConfig(f.run);
  if (!config.ok()) {
    std::cerr << "meshattn-train: " << config.status().message() << "\n";
    return 1;
  }
  const int threads = runtime::configureProcess({config->training.threads});
  at::set_num_threads(threads);
  tools::ProgressBar bar;
  absl::StatusOr<train::TrainingRunResult> run =
      train::runTraining(*config, f.run, threads, [&](std::string_view stage, double done, std::string_view detail) {
        detail.empty() ? bar.update(stage, done) : bar.update(stage, done, detail);
      });
  bar.finish();
  if (!run.ok()) {
    std::cerr << "meshattn-train: " << run.status().message() << "\n";
    return 1;
  }
  std::cout << summary(*run).dump(2) << "\n";
  return 0;
}
