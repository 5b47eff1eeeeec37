#include "train/training_run.h"

#include <torch/torch.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "train/model_evaluation.h"
#include "train/trainer.h"
#include "train/training_example.h"

namespace meshattn::train {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

absl::StatusOr<std::string> readText(const std::string& path) {
  std::ifstream in(path);
  if (!in) return absl::NotFoundError("cannot read " + path);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

// Steps until the last one, logging, validating and checkpointing on the config's schedule.
absl::Status trainLoop(Trainer& trainer, const TrainingOptions& o, const std::string& checkpoint, std::ostream& log,
                       const RunProgress& progress) {
  double recent_loss = 0;
  int recent = 0;
  while (!trainer.done()) {
    const StepReport r = trainer.step();
    recent_loss += r.loss;
    ++recent;
    const int taken = trainer.stepsTaken();
    if (progress) {
      progress("train", double(taken) / double(o.steps),
               absl::StrFormat("step %d/%d loss %.4g lr %.2g", taken, o.steps, r.loss, r.learning_rate));
    }
    if (taken % o.log_every == 0 || trainer.done()) {
      log << json{{"event", "step"},
                  {"step", taken},
                  {"loss", recent_loss / recent},
                  {"parts", metricsToJson(r.parts)},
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
      const ValidationReport v = trainer.validate();
      log << json{{"event", "validation"},
                  {"step", taken},
                  {"loss", v.loss},
                  {"parts", metricsToJson(v.parts)},
                  {"best", v.best}}
                 .dump()
          << "\n";
    }
    if (taken % o.checkpoint_every == 0 || trainer.done()) {
      if (absl::Status s = trainer.saveCheckpoint(checkpoint); !s.ok()) return s;
    }
    log.flush();
  }
  return absl::OkStatus();
}

// The record of a finished run: what the card says about how the model was made.
TrainingRecord makeRecord(const TrainingConfig& config, const TrainingRunOptions& options, const TrainingSets& sets,
                          Trainer& trainer, const std::string& architecture, int64_t parameters, int threads,
                          double data_seconds) {
  const TrainingOptions& o = config.training;
  TrainingRecord r;
  r.command = trainingRunCommand(options);
  r.seed = o.seed;
  r.steps = o.steps;
  r.best_step = trainer.bestStep();
  r.skipped_steps = trainer.skippedSteps();
  r.batch_meshes = o.batch_meshes;
  r.threads = threads;
  r.parameters = parameters;
  r.architecture = architecture;
  r.training_seconds = trainer.trainingSeconds();
  r.meshes_per_second = double(trainer.meshesSeen()) / trainer.stepSeconds();
  r.data_seconds = data_seconds;
  r.data = {config.task == tasks::ModelTask::kHks ? config.data.meshes : config.data.character,
            config.data.seed,
            config.data.max_angle_degrees,
            config.data.vary_shape,
            config.data.arbitrary_source,
            config.data.partial_fraction};
  r.split = {int64_t(sets.train.size()), int64_t(sets.validation.size()), int64_t(sets.test.size())};
  r.skipped_meshes = int64_t(sets.skipped.size());
  r.signal_targets_sha256 = sets.signal_targets_sha256;
  return r;
}

// The card and the record of a finished run: the best weights `best` evaluated on the
// validation and test splits, the config as written (`config_text`) with the model as parsed.
TrainingRunResult evaluateRun(const TrainingConfig& config, const TrainingRunOptions& options, const TrainingSets& sets,
                              Trainer& trainer, nn::MeshModel& best, int64_t parameters, int threads,
                              double data_seconds, const std::string& config_text) {
  TrainingRunResult result;
  tasks::ModelCard& card = result.card;
  card.name = config.name;
  card.version = config.version;
  card.task = config.task;
  card.package = config.name + ".meshattn";
  card.is_default = config.is_default;
  card.description = config.description;
  TrainingRecord& r = result.record;
  r = makeRecord(config, options, sets, trainer, tasks::ServedModel{card, best, parameters}.architecture(), parameters,
                 threads, data_seconds);
  r.validation_metrics = meanMetrics(evaluateModel(best, config.task, sets.validation), true);
  const std::vector<ExampleEvaluation> test_examples = evaluateModel(best, config.task, sets.test);
  r.test_metrics = meanMetrics(test_examples, true);
  for (const auto& [k, v] : r.test_metrics) {
    if (std::isfinite(v) && k.find('/') == std::string::npos) card.metrics["test_" + k] = v;
  }
  for (size_t i = 0; i < std::min<size_t>(3, test_examples.size()); ++i) {
    r.test_examples.push_back({test_examples[i].label, test_examples[i].metrics});
  }
  for (const ExampleEvaluation& e : test_examples) r.test_scores.push_back({e.label, e.variant, e.instance, e.metrics});
  r.config = json::parse(config_text);
  r.config["model"] = json::parse(nn::modelConfigToJson(config.model));
  card.training_json = trainingRecordToJson(r);
  return result;
}

}  // namespace

absl::StatusOr<TrainingConfig> loadTrainingRunConfig(const TrainingRunOptions& options) {
  absl::StatusOr<std::string> text = readText(options.config_path);
  if (!text.ok()) return text.status();
  absl::StatusOr<TrainingConfig> parsed =
      parseTrainingConfig(*text, fs::path(options.config_path).parent_path().string());
  if (!parsed.ok()) {
    return absl::InvalidArgumentError(absl::StrCat(options.config_path, ": ", parsed.status().message()));
  }
  TrainingConfig config = *std::move(parsed);
  if (options.task != tasks::toString(config.task)) {
    return absl::InvalidArgumentError(absl::StrCat("--task ", options.task, " but ", options.config_path, " is a ",
                                                   tasks::toString(config.task), " config"));
  }
  if (options.steps) {
    if (*options.steps < 1) return absl::InvalidArgumentError("--steps must be a positive integer");
    config.training.steps = *options.steps;
  }
  if (options.threads) {
    if (*options.threads < 0) return absl::InvalidArgumentError("--threads must be a non-negative integer");
    config.training.threads = *options.threads;
  }
  return config;
}

std::string trainingRunCommand(const TrainingRunOptions& o) {
  std::string command = "build/bin/meshattn-train --task " + o.task + " --config " + o.config_path;
  if (o.steps) command += " --steps " + std::to_string(*o.steps);
  if (o.threads) command += " --threads " + std::to_string(*o.threads);
  // A resumed run continues exactly, so the command with --resume reproduces it from any start.
  if (o.resume) command += " --work " + o.work + " --resume";
  return command;
}

absl::StatusOr<TrainingRunResult> runTraining(TrainingConfig config, const TrainingRunOptions& options, int threads,
                                              const RunProgress& progress) {
  // The config as written, for the record (its "model" replaced by the model as parsed).
  absl::StatusOr<std::string> config_text = readText(options.config_path);
  if (!config_text.ok()) return config_text.status();
  torch::manual_seed(config.training.seed);
  const auto data_start = Clock::now();
  geometry::Progress data_progress;
  if (progress) data_progress.report = [&](std::string_view stage, double f) { progress(stage, f, ""); };
  absl::StatusOr<TrainingSets> sets = buildTrainingSets(config, options.data, options.cache, data_progress);
  if (!sets.ok()) return sets.status();
  const double data_seconds = std::chrono::duration<double>(Clock::now() - data_start).count();
  if (config.task == tasks::ModelTask::kDeform && config.model.pose_joints == 0) {
    config.model.pose_joints = sets->pose_joints;
  }
  if (absl::StatusOr<nn::ModelConfig> ok = nn::parseModelConfig(nn::modelConfigToJson(config.model)); !ok.ok()) {
    return ok.status();
  }
  nn::MeshModel model(config.model);
  int64_t parameters = 0;
  for (const auto& p : model->parameters()) parameters += p.numel();

  std::error_code ec;
  fs::create_directories(options.work, ec);
  const std::string checkpoint = (fs::path(options.work) / (config.name + ".checkpoint")).string();
  const std::string log_path = (fs::path(options.work) / (config.name + ".log.jsonl")).string();
  Trainer trainer(config, model, *sets);
  if (options.resume) {
    absl::Status s = trainer.loadCheckpoint(checkpoint);
    if (s.ok()) {
      std::cerr << "resuming " << config.name << " at step " << trainer.stepsTaken() << "\n";
    } else if (s.code() != absl::StatusCode::kNotFound) {
      return s;
    }
  }
  std::ofstream log(log_path, options.resume ? std::ios::app : std::ios::trunc);
  if (!log) return absl::PermissionDeniedError("cannot write " + log_path);
  std::cerr << config.name << ": " << parameters << " parameters, " << sets->train.size() << " training / "
            << sets->validation.size() << " validation / " << sets->test.size() << " test meshes, " << threads
            << " threads\n";
  if (absl::Status s = trainLoop(trainer, config.training, checkpoint, log, progress); !s.ok()) return s;
  if (absl::Status s = trainer.health(); !s.ok()) {
    log << json{{"event", "diverged"}, {"step", trainer.stepsTaken()}, {"message", std::string(s.message())}}.dump()
        << "\n";
    return absl::AbortedError(absl::StrCat(config.name, ": ", s.message(),
                                           "; to keep the best weights as the model, run again with --resume --steps ",
                                           trainer.stepsTaken()));
  }

  // The best validation weights, evaluated on validation and test, become the model.
  nn::MeshModel best = trainer.bestModel();
  TrainingRunResult result =
      evaluateRun(config, options, *sets, trainer, best, parameters, threads, data_seconds, *config_text);
  const tasks::ModelCard& card = result.card;
  const TrainingRecord& r = result.record;
  if (absl::Status s = tasks::saveModelWithCard(options.out, card, best); !s.ok()) return s;
  std::ofstream(fs::path(options.out) / (config.name + ".md")) << markdownCard(card, r);
  log << json{{"event", "done"},
              {"validation", metricsToJson(r.validation_metrics)},
              {"test", metricsToJson(r.test_metrics)}}
             .dump()
      << "\n";
  return result;
}

}  // namespace meshattn::train
