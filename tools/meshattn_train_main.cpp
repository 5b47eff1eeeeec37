// meshattn-train: trains a model from a training config and writes it, with its model card, where
// the server loads models from.
//
//   meshattn-train --task signals|deform|hks --config FILE
//                  [--out models/] [--data data/] [--cache data/cache/] [--work build/train/]
//                  [--resume] [--steps N] [--threads N]
//
// --work holds the run's checkpoint (NAME.checkpoint) and JSON log (NAME.log.jsonl, one object a
// line: steps, validations, the final evaluation, or the divergence that ended the run without a
// model: Trainer::health). --resume continues from the checkpoint. The model card (NAME.json and
// NAME.md) records the data, the split, the config, the parameter count, this command, the seeds,
// the steps, the wall time, throughput and the validation and test metrics.
#include <torch/torch.h>

#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "tools/progress_bar.h"
#include "train/model_evaluation.h"
#include "train/trainer.h"
#include "train/training_config.h"
#include "train/training_example.h"
#include "worker/runtime/process_setup.h"
#include "worker/tasks/model_registry.h"

namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using namespace meshattn;

int usage() {
  std::cerr << "usage: meshattn-train --task signals|deform|hks --config FILE [--out DIR] [--data DIR] [--cache DIR]\n"
               "                      [--work DIR] [--resume] [--steps N] [--threads N]\n";
  return 2;
}

int fail(const std::string& message) {
  std::cerr << "meshattn-train: " << message << "\n";
  return 1;
}

json metricsJson(const std::map<std::string, double>& m) {
  json j = json::object();
  for (const auto& [k, v] : m) j[k] = std::isfinite(v) ? json(v) : json(nullptr);
  return j;
}

std::string markdownCard(const tasks::ModelCard& card, const json& t) {
  std::ostringstream md;
  md << "# " << card.name << " (version " << card.version << ")\n\n" << card.description << "\n\n";
  md << "| | |\n|---|---|\n";
  md << "| task | " << tasks::toString(card.task) << " |\n";
  md << "| architecture | " << t["architecture"].get<std::string>() << " |\n";
  md << "| parameters | " << t["parameters"].get<int64_t>() << " |\n";
  md << "| data | " << t["data"]["source"].get<std::string>() << " |\n";
  md << "| split | " << t["split"]["train"].get<int64_t>() << " train / " << t["split"]["validation"].get<int64_t>()
     << " validation / " << t["split"]["test"].get<int64_t>() << " test |\n";
  md << "| steps | " << t["steps"].get<int64_t>() << " (best validation at step " << t["best_step"].get<int64_t>()
     << "), batches of " << t["batch_meshes"].get<int64_t>() << " meshes |\n";
  md << "| seeds | training " << t["seed"].get<uint64_t>() << ", data " << t["data"]["seed"].get<uint64_t>() << " |\n";
  md << absl::StrFormat("| wall time | %.0f s training (%.2f meshes/s forward and backward), %.0f s data |\n",
                        t["training_seconds"].get<double>(), t["meshes_per_second"].get<double>(),
                        t["data_seconds"].get<double>());
  md << "| threads | " << t["threads"].get<int64_t>() << " |\n\n";
  md << "Reproduce (from the repository root, after `scripts/fetch-data`):\n\n```\n"
     << t["command"].get<std::string>() << "\n```\n\n";
  auto table = [&](const char* title, const json& m) {
    md << "## " << title << "\n\n| metric | value |\n|---|---|\n";
    for (const auto& [k, v] : m.items()) {
      if (v.is_number()) md << absl::StrFormat("| %s | %.6g |\n", k, v.get<double>());
    }
    md << "\n";
  };
  table("Validation metrics", t["validation_metrics"]);
  table("Test metrics (held-out poses, shapes or meshes)", t["test_metrics"]);
  md << "## Config\n\n```json\n" << t["config"].dump(2) << "\n```\n";
  return md.str();
}

}  // namespace

int main(int argc, char** argv) {
  std::map<std::string, std::string> opt = {
      {"out", "models"}, {"data", "data"}, {"cache", "data/cache"}, {"work", "build/train"}};
  bool resume = false;
  for (int i = 1; i < argc; ++i) {
    std::string k = argv[i];
    if (k == "--resume") {
      resume = true;
    } else if (k.rfind("--", 0) == 0 && i + 1 < argc) {
      opt[k.substr(2)] = argv[++i];
    } else {
      return usage();
    }
  }
  if (!opt.count("task") || !opt.count("config")) return usage();
  for (const auto& [k, v] : opt) {
    static const std::vector<std::string> kKnown = {"task",  "config", "out",   "data",
                                                    "cache", "work",   "steps", "threads"};
    if (std::find(kKnown.begin(), kKnown.end(), k) == kKnown.end()) return fail("unknown flag --" + k);
  }
  std::ifstream in(opt["config"]);
  if (!in) return fail("cannot read " + opt["config"]);
  std::stringstream text;
  text << in.rdbuf();
  absl::StatusOr<train::TrainingConfig> parsed =
      train::parseTrainingConfig(text.str(), fs::path(opt["config"]).parent_path().string());
  if (!parsed.ok()) return fail(opt["config"] + ": " + std::string(parsed.status().message()));
  train::TrainingConfig config = *parsed;
  if (opt["task"] != tasks::toString(config.task)) {
    return fail(absl::StrCat("--task ", opt["task"], " but ", opt["config"], " is a ", tasks::toString(config.task),
                             " config"));
  }
  if (opt.count("steps") && (!absl::SimpleAtoi(opt["steps"], &config.training.steps) || config.training.steps < 1)) {
    return fail("--steps must be a positive integer");
  }
  if (opt.count("threads") &&
      (!absl::SimpleAtoi(opt["threads"], &config.training.threads) || config.training.threads < 0)) {
    return fail("--threads must be a non-negative integer");
  }
  const int threads = runtime::configureProcess({config.training.threads});
  at::set_num_threads(threads);
  torch::manual_seed(config.training.seed);

  // The exact command, for the card.
  std::string command = "build/bin/meshattn-train --task " + opt["task"] + " --config " + opt["config"];
  if (opt.count("steps")) command += " --steps " + opt["steps"];

  const auto data_start = std::chrono::steady_clock::now();
  tools::ProgressBar bar;
  geometry::Progress progress;
  progress.report = [&bar](std::string_view stage, double f) { bar.update(stage, f); };
  absl::StatusOr<train::TrainingSets> sets = train::buildTrainingSets(config, opt["data"], opt["cache"], progress);
  if (!sets.ok()) return fail(std::string(sets.status().message()));
  const double data_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - data_start).count();
  if (config.task == tasks::ModelTask::kDeform && config.model.pose_joints == 0) {
    config.model.pose_joints = sets->pose_joints;
  }
  if (absl::StatusOr<nn::ModelConfig> ok = nn::parseModelConfig(nn::modelConfigToJson(config.model)); !ok.ok()) {
    return fail(std::string(ok.status().message()));
  }
  nn::MeshModel model(config.model);
  int64_t parameters = 0;
  for (const auto& p : model->parameters()) parameters += p.numel();

  std::error_code ec;
  fs::create_directories(opt["work"], ec);
  const std::string checkpoint = (fs::path(opt["work"]) / (config.name + ".checkpoint")).string();
  const std::string log_path = (fs::path(opt["work"]) / (config.name + ".log.jsonl")).string();
  train::Trainer trainer(config, model, *sets);
  if (resume) {
    absl::Status s = trainer.loadCheckpoint(checkpoint);
    if (s.ok()) {
      std::cerr << "resuming " << config.name << " at step " << trainer.stepsTaken() << "\n";
    } else if (s.code() != absl::StatusCode::kNotFound) {
      return fail(std::string(s.message()));
    }
  }
  std::ofstream log(log_path, resume ? std::ios::app : std::ios::trunc);
  if (!log) return fail("cannot write " + log_path);
  std::cerr << config.name << ": " << parameters << " parameters, " << sets->train.size() << " training / "
            << sets->validation.size() << " validation / " << sets->test.size() << " test meshes, " << threads
            << " threads\n";

  const train::TrainingOptions& o = config.training;
  double recent_loss = 0;
  int recent = 0;
  while (!trainer.done()) {
    const train::StepReport r = trainer.step();
    recent_loss += r.loss;
    ++recent;
    const int taken = trainer.stepsTaken();
    bar.update("train", double(taken) / double(o.steps),
               absl::StrFormat("step %d/%d loss %.4g lr %.2g", taken, o.steps, r.loss, r.learning_rate));
    if (taken % o.log_every == 0 || trainer.done()) {
      log << json{{"event", "step"},
                  {"step", taken},
                  {"loss", recent_loss / recent},
                  {"parts", metricsJson(r.parts)},
                  {"learning_rate", r.learning_rate},
                  {"gradient_norm", r.gradient_norm},
                  {"seconds_per_step", r.seconds},
                  {"skipped_steps", trainer.skippedSteps()},
                  {"meshes_per_second", double(trainer.meshesSeen()) / trainer.stepSeconds()}}
                 .dump()
          << "\n";
      recent_loss = 0;
      recent = 0;
    }
    if (taken % o.validate_every == 0 || trainer.done()) {
      const train::ValidationReport v = trainer.validate();
      log << json{{"event", "validation"},
                  {"step", taken},
                  {"loss", v.loss},
                  {"parts", metricsJson(v.parts)},
                  {"best", v.best}}
                 .dump()
          << "\n";
    }
    if (taken % o.checkpoint_every == 0 || trainer.done()) {
      if (absl::Status s = trainer.saveCheckpoint(checkpoint); !s.ok()) return fail(std::string(s.message()));
    }
    log.flush();
  }
  bar.finish();
  // A diverged run writes no model: its checkpoint stays, and the message says what to change. Resumed
  // with --steps at the steps taken, the run is done at once and writes its best weights.
  if (absl::Status s = trainer.health(); !s.ok()) {
    log << json{{"event", "diverged"}, {"step", trainer.stepsTaken()}, {"message", std::string(s.message())}}.dump()
        << "\n";
    return fail(absl::StrCat(config.name, ": ", s.message(), "; to keep the best weights as the model, run again with ",
                             "--resume --steps ", trainer.stepsTaken()));
  }

  // The best validation weights, evaluated on validation and test, become the model.
  nn::MeshModel best = trainer.bestModel();
  const auto validation = train::meanMetrics(train::evaluateModel(best, config.task, sets->validation), true);
  const std::vector<train::ExampleEvaluation> test_examples = train::evaluateModel(best, config.task, sets->test);
  const auto test = train::meanMetrics(test_examples, true);
  tasks::ModelCard card;
  card.name = config.name;
  card.version = config.version;
  card.task = config.task;
  card.package = config.name + ".meshattn";
  card.is_default = config.is_default;
  card.description = config.description;
  for (const auto& [k, v] : test)
    if (std::isfinite(v) && k.find('/') == std::string::npos) card.metrics["test_" + k] = v;
  json t;
  t["command"] = command;
  t["seed"] = o.seed;
  t["steps"] = o.steps;
  t["best_step"] = trainer.bestStep();
  t["skipped_steps"] = trainer.skippedSteps();
  t["batch_meshes"] = o.batch_meshes;
  t["threads"] = threads;
  t["parameters"] = parameters;
  t["architecture"] = tasks::ServedModel{card, best, parameters}.architecture();
  t["training_seconds"] = trainer.trainingSeconds();
  t["meshes_per_second"] = double(trainer.meshesSeen()) / trainer.stepSeconds();
  t["data_seconds"] = data_seconds;
  t["data"] = {{"source", config.task == tasks::ModelTask::kHks ? config.data.meshes : config.data.character},
               {"seed", config.data.seed},
               {"max_angle_degrees", config.data.max_angle_degrees},
               {"vary_shape", config.data.vary_shape},
               {"arbitrary_source", config.data.arbitrary_source},
               {"partial_fraction", config.data.partial_fraction}};
  t["split"] = {{"train", sets->train.size()}, {"validation", sets->validation.size()}, {"test", sets->test.size()}};
  if (!sets->skipped.empty()) t["skipped_meshes"] = sets->skipped.size();
  t["validation_metrics"] = metricsJson(validation);
  t["test_metrics"] = metricsJson(test);
  // The first test examples' own metrics: what the bundled-model test reproduces.
  t["test_examples"] = json::array();
  for (size_t i = 0; i < std::min<size_t>(3, test_examples.size()); ++i) {
    t["test_examples"].push_back(
        {{"label", test_examples[i].label}, {"metrics", metricsJson(test_examples[i].metrics)}});
  }
  t["config"] = json::parse(text.str());
  t["config"]["model"] = json::parse(nn::modelConfigToJson(config.model));
  card.training_json = t.dump();
  if (absl::Status s = tasks::saveModelWithCard(opt["out"], card, best); !s.ok()) return fail(std::string(s.message()));
  std::ofstream md{fs::path(opt["out"]) / (config.name + ".md")};
  md << markdownCard(card, t);
  log << json{{"event", "done"}, {"validation", metricsJson(validation)}, {"test", metricsJson(test)}}.dump() << "\n";
  std::cout << json{{"name", card.name},
                    {"parameters", parameters},
                    {"meshes_per_second", t["meshes_per_second"]},
                    {"training_seconds", t["training_seconds"]},
                    {"validation", t["validation_metrics"]},
                    {"test", t["test_metrics"]}}
                   .dump(2)
            << "\n";
  return 0;
}
