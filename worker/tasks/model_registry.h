// ModelRegistry: the served models, loaded once at start from a folder of model cards.
//
// A folder holds, per model, a card `NAME.json` and the package it names:
//   { "name": "hand-signals", "version": "3", "task": "signals" | "hks" | "deform",
//     "package": "hand-signals.meshattn", "default": true,
//     "description": "...", "metrics": { "test_psnr_db": 31.2 } }
// Loading checks every card and package (model_package.h) and fails naming the file; a folder
// without cards gives an empty registry. After loading the registry is read-only, so workers share
// it without locks.
#pragma once

#include <map>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "worker/geometry/operator_set.h"
#include "worker/nn/model.h"

namespace meshattn::tasks {

enum class ModelTask { kSignals, kHks, kDeform };
const char* toString(ModelTask task);
absl::StatusOr<ModelTask> parseModelTask(const std::string& name);

struct ModelCard {
  std::string name;
  std::string version;
  ModelTask task = ModelTask::kSignals;
  std::string package;  // file name, relative to the card's folder
  bool is_default = false;
  std::string description;
  std::map<std::string, double> metrics;
  // How the model was made (data, split, command, seed, steps, wall time): a JSON object kept
  // verbatim; "" when the card has none.
  std::string training_json;
};

// Parses a card; INVALID_ARGUMENT names the bad field.
absl::StatusOr<ModelCard> parseModelCard(const std::string& json);
std::string modelCardToJson(const ModelCard& card);

// Writes `card.package` (the model package) and `<card.name>.json` into `folder` (created if
// needed): what the trainer and meshattn-model produce and ModelRegistry::load reads.
absl::Status saveModelWithCard(const std::string& folder, const ModelCard& card, nn::MeshModel& model);

struct ServedModel {
  ModelCard card;
  nn::MeshModel model{nullptr};  // eval mode; inference only under torch::NoGradGuard
  int64_t parameters = 0;
  // "poissonnet+sa", "diffusionnet+ca", ...
  std::string architecture() const;
  // Pose values a deform model expects (joints x 3); 0 when the model takes none.
  int64_t poseLength() const;
  // The operator tiers the model reads: the intrinsic tier always, the vertex tier for a
  // DiffusionNet backbone, the eigenpairs for a DiffusionNet backbone or HKS input.
  std::vector<geometry::OperatorTier> operatorTiers() const;
  bool needsEigenpairs() const;
  std::string qualifiedName() const { return card.name + "@" + card.version; }
};

class ModelRegistry {
 public:
  // Loads every `*.json` card in `folder` (a missing folder is an error; an empty one is not).
  static absl::StatusOr<std::unique_ptr<ModelRegistry>> load(const std::string& folder);
  // A registry of models built in code (tests).
  explicit ModelRegistry(std::vector<std::shared_ptr<const ServedModel>> models);

  // By name; NOT_FOUND names the known models.
  absl::StatusOr<std::shared_ptr<const ServedModel>> find(const std::string& name) const;
  // `name` or, when empty, the default model of `task` (the card marked default, else the only
  // one); NOT_FOUND / INVALID_ARGUMENT when missing or of another task.
  absl::StatusOr<std::shared_ptr<const ServedModel>> resolve(const std::string& name, ModelTask task) const;
  const std::vector<std::shared_ptr<const ServedModel>>& models() const { return models_; }
  bool isDefault(const ServedModel& model) const;

 private:
  std::vector<std::shared_ptr<const ServedModel>> models_;
};

}  // namespace meshattn::tasks
