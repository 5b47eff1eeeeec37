#include "train/training_config.h"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"

namespace meshattn::train {
namespace {

using nlohmann::json;

// Reads the fields of one JSON object section, refusing unknown ones.
class Section {
 public:
  Section(const json& j, std::string name) : j_(j), name_(std::move(name)) {}

  template <typename T>
  Section& field(const char* key, T* out) {
    known_.push_back(key);
    if (!status_.ok() || !j_.contains(key)) return *this;
    try {
      *out = j_.at(key).get<T>();
    } catch (const json::exception& e) {
      status_ = absl::InvalidArgumentError(absl::StrCat(name_, ".", key, ": ", e.what()));
    }
    return *this;
  }

  absl::Status finish() const {
    if (!status_.ok()) return status_;
    for (const auto& [key, value] : j_.items()) {
      if (std::find(known_.begin(), known_.end(), key) == known_.end()) {
        return absl::InvalidArgumentError(
            absl::StrCat(name_, " has an unknown field '", key, "' (known: ", absl::StrJoin(known_, ", "), ")"));
      }
    }
    return absl::OkStatus();
  }

 private:
  const json& j_;
  std::string name_;
  std::vector<std::string> known_;
  absl::Status status_;
};

// A list of re-triangulation kinds by name; `field` names it in the error.
absl::Status parseRemeshing(const char* field, const std::vector<std::string>& names, std::vector<Remeshing>* out) {
  constexpr Remeshing kAll[] = {Remeshing::kOriginal,        Remeshing::kCoarsened,    Remeshing::kSubdivided,
                                Remeshing::kVariableDensity, Remeshing::kRandomRemesh, Remeshing::kIsotropicRemesh};
  std::vector<Remeshing> parsed;
  for (const std::string& name : names) {
    const Remeshing* found =
        std::find_if(std::begin(kAll), std::end(kAll), [&](Remeshing r) { return name == toString(r); });
    if (found == std::end(kAll)) {
      return absl::InvalidArgumentError(absl::StrCat("data.", field, ": '", name,
                                                     "' is not original, coarsened, subdivided, variable_density, "
                                                     "random_remesh or isotropic_remesh"));
    }
    parsed.push_back(*found);
  }
  if (!parsed.empty()) *out = parsed;
  return absl::OkStatus();
}

absl::Status check(bool ok, const std::string& message) {
  return ok ? absl::OkStatus() : absl::InvalidArgumentError(message);
}

// The model: inline, or a file next to the config.
absl::StatusOr<nn::ModelConfig> parseModelSection(const json& model, const std::string& config_folder) {
  std::string model_text;
  if (model.is_string()) {
    const std::filesystem::path p = std::filesystem::path(config_folder) / model.get<std::string>();
    std::ifstream in(p);
    if (!in) return absl::NotFoundError(absl::StrCat("model: cannot read ", p.string()));
    std::stringstream ss;
    ss << in.rdbuf();
    model_text = ss.str();
  } else if (model.is_object()) {
    model_text = model.dump();
  } else {
    return absl::InvalidArgumentError("model: a model config object or the path of one is required");
  }
  return nn::parseModelConfig(model_text);
}

absl::Status parseDataSection(const json& data, DataConfig& d) {
  std::vector<std::string> remeshing, validation_remeshing, test_remeshing;
  Section ds(data, "data");
  ds.field("character", &d.character)
      .field("meshes", &d.meshes)
      .field("train", &d.train)
      .field("validation", &d.validation)
      .field("test", &d.test)
      .field("seed", &d.seed)
      .field("max_angle_degrees", &d.max_angle_degrees)
      .field("min_angle_degrees", &d.min_angle_degrees)
      .field("vary_shape", &d.vary_shape)
      .field("arbitrary_source", &d.arbitrary_source)
      .field("train_remeshing", &remeshing)
      .field("validation_remeshing", &validation_remeshing)
      .field("test_remeshing", &test_remeshing)
      .field("test_every_remeshing", &d.test_every_remeshing)
      .field("partial_fraction", &d.partial_fraction)
      .field("max_removed", &d.max_removed)
      .field("hks_eigenpairs", &d.hks_eigenpairs)
      .field("hks_min_vertices", &d.hks_min_vertices)
      .field("hks_max_vertices", &d.hks_max_vertices)
      .field("hks_folds", &d.hks_folds)
      .field("hks_fold", &d.hks_fold)
      .field("targets", &d.targets)
      .field("signals_encoder", &d.signals_encoder);
  if (absl::Status s = ds.finish(); !s.ok()) return s;
  if (absl::Status s = parseRemeshing("train_remeshing", remeshing, &d.train_remeshing); !s.ok()) return s;
  if (absl::Status s = parseRemeshing("validation_remeshing", validation_remeshing, &d.validation_remeshing); !s.ok()) {
    return s;
  }
  return parseRemeshing("test_remeshing", test_remeshing, &d.test_remeshing);
}

absl::Status parseTrainingSection(const json& training, TrainingOptions& o) {
  std::string schedule = "cosine", weighting = "vertex";
  Section ts(training, "training");
  ts.field("steps", &o.steps)
      .field("batch_meshes", &o.batch_meshes)
      .field("learning_rate", &o.learning_rate)
      .field("schedule", &schedule)
      .field("warmup_steps", &o.warmup_steps)
      .field("final_learning_rate", &o.final_learning_rate)
      .field("step_every", &o.step_every)
      .field("step_factor", &o.step_factor)
      .field("clip_grad_norm", &o.clip_grad_norm)
      .field("skip_loss_factor", &o.skip_loss_factor)
      .field("max_skipped_in_a_row", &o.max_skipped_in_a_row)
      .field("weight_decay", &o.weight_decay)
      .field("validate_every", &o.validate_every)
      .field("checkpoint_every", &o.checkpoint_every)
      .field("log_every", &o.log_every)
      .field("seed", &o.seed)
      .field("threads", &o.threads)
      .field("jacobian_weight", &o.jacobian_weight)
      .field("finger_weight", &o.finger_weight)
      .field("rotation_degrees", &o.rotation_degrees)
      .field("operator_eigenpairs", &o.operator_eigenpairs)
      .field("loss_weighting", &weighting);
  if (absl::Status s = ts.finish(); !s.ok()) return s;
  if (schedule == "constant") {
    o.schedule = LearningRateSchedule::kConstant;
  } else if (schedule == "cosine") {
    o.schedule = LearningRateSchedule::kCosine;
  } else if (schedule == "step") {
    o.schedule = LearningRateSchedule::kStep;
  } else {
    return absl::InvalidArgumentError(
        absl::StrCat("training.schedule: '", schedule, "' is not constant, cosine or step"));
  }
  if (weighting == "vertex") {
    o.loss_weighting = LossWeighting::kVertex;
  } else if (weighting == "area") {
    o.loss_weighting = LossWeighting::kArea;
  } else {
    return absl::InvalidArgumentError(absl::StrCat("training.loss_weighting: '", weighting, "' is not vertex or area"));
  }

  return absl::OkStatus();
}

// Ranges of every field, and that the model fits the task.
absl::Status checkTrainingConfig(const TrainingConfig& c) {
  const DataConfig& d = c.data;
  const TrainingOptions& o = c.training;
  const bool skinned = c.task != tasks::ModelTask::kHks;
  for (absl::Status s : {
           check(!skinned || !d.character.empty(), "data.character: signals and deform need a skinned character"),
           check(skinned || !d.meshes.empty(), "data.meshes: hks needs a folder of meshes"),
           check(d.train >= 1 && d.validation >= 1 && d.test >= 1, "data: train, validation and test must be >= 1"),
           check(d.max_angle_degrees >= 0 && d.max_angle_degrees <= 180, "data.max_angle_degrees: outside [0, 180]"),
           check(d.min_angle_degrees >= 0 && d.min_angle_degrees <= d.max_angle_degrees,
                 "data.min_angle_degrees: outside [0, max_angle_degrees]"),
           check(d.partial_fraction >= 0 && d.partial_fraction <= 1, "data.partial_fraction: outside [0, 1]"),
           check(d.max_removed >= 0 && d.max_removed < 0.9, "data.max_removed: outside [0, 0.9)"),
           check(d.hks_eigenpairs >= 2, "data.hks_eigenpairs: at least 2"),
           check(d.hks_min_vertices >= 4 && d.hks_max_vertices >= d.hks_min_vertices,
                 "data.hks_min_vertices / hks_max_vertices: need 4 <= min <= max"),
           check(o.steps >= 1, "training.steps: at least 1"),
           check(o.batch_meshes >= 1, "training.batch_meshes: at least 1"),
           check(o.learning_rate > 0 && std::isfinite(o.learning_rate), "training.learning_rate: must be positive"),
           check(o.final_learning_rate >= 0, "training.final_learning_rate: must be >= 0"),
           check(o.warmup_steps >= 0, "training.warmup_steps: must be >= 0"),
           check(o.schedule != LearningRateSchedule::kStep || o.step_every >= 1,
                 "training.step_every: the step schedule needs step_every >= 1"),
           check(o.clip_grad_norm >= 0, "training.clip_grad_norm: must be >= 0 (0: off)"),
           check(o.skip_loss_factor == 0 || o.skip_loss_factor > 1, "training.skip_loss_factor: 0 (off) or > 1"),
           check(o.max_skipped_in_a_row >= 0, "training.max_skipped_in_a_row: must be >= 0 (0: never)"),
           check(o.validate_every >= 1 && o.checkpoint_every >= 1 && o.log_every >= 1,
                 "training.validate_every, checkpoint_every and log_every: at least 1"),
           check(o.threads >= 0, "training.threads: must be >= 0 (0: every core)"),
           check(o.jacobian_weight >= 0 && o.finger_weight >= 0, "training: loss weights must be >= 0"),
           check(o.rotation_degrees >= 0 && o.rotation_degrees <= 180, "training.rotation_degrees: outside [0, 180]"),
           check(o.operator_eigenpairs >= 2, "training.operator_eigenpairs: at least 2"),
       }) {
    if (!s.ok()) return s;
  }
  // The model must fit the task.
  const bool njf = c.model.head == nn::HeadType::kNjf;
  if ((c.task == tasks::ModelTask::kDeform) != njf) {
    return absl::InvalidArgumentError("model.head: deform models have the njf head, signals and hks the linear one");
  }
  if (c.task == tasks::ModelTask::kDeform && !nn::MeshModelImpl::configTakesPose(c.model)) {
    return absl::InvalidArgumentError(
        "model: a deform model takes the pose (cross_attention_blocks, concat_pose or pose_every_block)");
  }
  if ((c.model.input == nn::InputFeatures::kCustom) != !c.data.signals_encoder.empty()) {
    return absl::InvalidArgumentError(
        "model.input: the trainer makes xyz or hks inputs, and custom ones only from a data.signals_encoder");
  }
  if (!c.data.signals_encoder.empty() && c.task != tasks::ModelTask::kDeform) {
    return absl::InvalidArgumentError("data.signals_encoder: only deform models take an encoder's signals");
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<TrainingConfig> parseTrainingConfig(const std::string& text, const std::string& config_folder) {
  json j;
  try {
    j = json::parse(text);
  } catch (const json::exception& e) {
    return absl::InvalidArgumentError(absl::StrCat("training config is not valid JSON: ", e.what()));
  }
  if (!j.is_object()) return absl::InvalidArgumentError("training config must be a JSON object");
  TrainingConfig c;
  std::string task;
  json model, data = json::object(), training = json::object();
  Section top(j, "training config");
  top.field("task", &task)
      .field("name", &c.name)
      .field("description", &c.description)
      .field("version", &c.version)
      .field("default", &c.is_default)
      .field("model", &model)
      .field("data", &data)
      .field("training", &training);
  if (absl::Status s = top.finish(); !s.ok()) return s;
  absl::StatusOr<tasks::ModelTask> t = tasks::parseModelTask(task);
  if (!t.ok()) return absl::InvalidArgumentError(absl::StrCat("task: ", t.status().message()));
  c.task = *t;
  if (c.name.empty()) return absl::InvalidArgumentError("name: a model name is required");
  absl::StatusOr<nn::ModelConfig> mc = parseModelSection(model, config_folder);
  if (!mc.ok()) return mc.status();
  c.model = *mc;
  if (absl::Status s = parseDataSection(data, c.data); !s.ok()) return s;
  if (absl::Status s = parseTrainingSection(training, c.training); !s.ok()) return s;
  if (absl::Status s = checkTrainingConfig(c); !s.ok()) return s;
  return c;
}

double learningRateAt(const TrainingOptions& o, int step) {
  const double warm = o.warmup_steps > 0 ? std::min(1.0, double(step + 1) / double(o.warmup_steps)) : 1.0;
  double rate = o.learning_rate;
  switch (o.schedule) {
    case LearningRateSchedule::kConstant:
      break;
    case LearningRateSchedule::kCosine: {
      const double t = o.steps > 1 ? double(step) / double(o.steps - 1) : 1.0;
      rate = o.final_learning_rate + 0.5 * (o.learning_rate - o.final_learning_rate) * (1.0 + std::cos(M_PI * t));
      break;
    }
    case LearningRateSchedule::kStep:
      rate = o.learning_rate * std::pow(o.step_factor, double(step / o.step_every));
      break;
  }
  return warm * rate;
}

}  // namespace meshattn::train
