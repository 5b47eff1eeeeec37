#include "worker/tasks/model_registry.h"

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "worker/geometry/mesh_parsers.h"
#include "worker/nn/model_package.h"

namespace meshattn::tasks {

namespace fs = std::filesystem;
using nlohmann::json;

const char* toString(ModelTask task) {
  switch (task) {
    case ModelTask::kSignals:
      return "signals";
    case ModelTask::kHks:
      return "hks";
    case ModelTask::kDeform:
      return "deform";
  }
  return "?";
}

absl::StatusOr<ModelTask> parseModelTask(const std::string& name) {
  if (name == "signals") return ModelTask::kSignals;
  if (name == "hks") return ModelTask::kHks;
  if (name == "deform") return ModelTask::kDeform;
  return absl::InvalidArgumentError(absl::StrCat("unknown model task \"", name, "\" (signals, hks, deform)"));
}

absl::StatusOr<ModelCard> parseModelCard(const std::string& text) {
  json j = json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded() || !j.is_object()) return absl::InvalidArgumentError("model card: not a JSON object");
  ModelCard card;
  auto str = [&](const char* key, std::string* out, bool required) -> absl::Status {
    if (!j.contains(key)) {
      return required ? absl::InvalidArgumentError(absl::StrCat("model card: missing \"", key, "\""))
                      : absl::OkStatus();
    }
    if (!j[key].is_string())
      return absl::InvalidArgumentError(absl::StrCat("model card: \"", key, "\" must be a string"));
    *out = j[key].get<std::string>();
    return absl::OkStatus();
  };
  std::string task;
  for (auto [key, out, required] : {std::tuple{"name", &card.name, true},
                                    {"version", &card.version, true},
                                    {"task", &task, true},
                                    {"package", &card.package, true},
                                    {"description", &card.description, false}}) {
    if (absl::Status s = str(key, out, required); !s.ok()) return s;
  }
  if (card.name.empty()) return absl::InvalidArgumentError("model card: \"name\" is empty");
  absl::StatusOr<ModelTask> t = parseModelTask(task);
  if (!t.ok())
    return absl::InvalidArgumentError(absl::StrCat("model card \"", card.name, "\": ", t.status().message()));
  card.task = *t;
  if (j.contains("default")) {
    if (!j["default"].is_boolean()) return absl::InvalidArgumentError("model card: \"default\" must be a boolean");
    card.is_default = j["default"].get<bool>();
  }
  if (j.contains("metrics")) {
    if (!j["metrics"].is_object()) return absl::InvalidArgumentError("model card: \"metrics\" must be an object");
    for (auto& [k, v] : j["metrics"].items()) {
      if (!v.is_number())
        return absl::InvalidArgumentError(absl::StrCat("model card: metric \"", k, "\" must be a number"));
      card.metrics[k] = v.get<double>();
    }
  }
  if (j.contains("training")) {
    if (!j["training"].is_object()) return absl::InvalidArgumentError("model card: \"training\" must be an object");
    card.training_json = j["training"].dump();
  }
  return card;
}

std::string modelCardToJson(const ModelCard& card) {
  json j = {{"name", card.name},       {"version", card.version},    {"task", toString(card.task)},
            {"package", card.package}, {"default", card.is_default}, {"description", card.description},
            {"metrics", card.metrics}};
  if (!card.training_json.empty()) j["training"] = json::parse(card.training_json);
  return j.dump(2);
}

absl::Status saveModelWithCard(const std::string& folder, const ModelCard& card, nn::MeshModel& model) {
  if (card.name.empty() || card.package.empty())
    return absl::InvalidArgumentError("model card needs a name and a package");
  std::error_code ec;
  fs::create_directories(folder, ec);
  if (ec) return absl::InternalError(absl::StrCat("cannot create ", folder, ": ", ec.message()));
  if (absl::Status s = nn::saveModel((fs::path(folder) / card.package).string(), model); !s.ok()) return s;
  const fs::path card_path = fs::path(folder) / (card.name + ".json");
  std::ofstream out(card_path);
  out << modelCardToJson(card) << "\n";
  if (!out) return absl::InternalError(absl::StrCat("cannot write ", card_path.string()));
  return absl::OkStatus();
}

std::string ServedModel::architecture() const {
  const nn::ModelConfig& c = model->config;
  std::string a = c.backbone == nn::Backbone::kPoissonNet ? "poissonnet" : "diffusionnet";
  if (!c.self_attention_blocks.empty()) a += c.naive_attention ? "+sa(naive)" : "+sa";
  if (!c.cross_attention_blocks.empty()) a += "+ca";
  if (c.concat_pose) a += "+pose";
  if (c.pose_every_block) a += "+posemlp";
  if (c.head == nn::HeadType::kNjf) a += "+njf";
  return a;
}

int64_t ServedModel::poseLength() const { return model->takesPose() ? model->config.pose_joints * 3 : 0; }

bool ServedModel::needsEigenpairs() const {
  return model->config.backbone == nn::Backbone::kDiffusionNet || model->config.input == nn::InputFeatures::kHks;
}

std::vector<geometry::OperatorTier> ServedModel::operatorTiers() const {
  std::vector<geometry::OperatorTier> tiers = {geometry::OperatorTier::kIntrinsic};
  if (model->config.backbone == nn::Backbone::kDiffusionNet) tiers.push_back(geometry::OperatorTier::kVertex);
  if (needsEigenpairs()) tiers.push_back(geometry::OperatorTier::kEigenpairs);
  return tiers;
}

absl::StatusOr<std::unique_ptr<ModelRegistry>> ModelRegistry::load(const std::string& folder) {
  std::error_code ec;
  if (!fs::is_directory(folder, ec))
    return absl::NotFoundError(absl::StrCat("model folder ", folder, " does not exist"));
  std::vector<fs::path> cards;
  for (const auto& e : fs::directory_iterator(folder)) {
    if (e.is_regular_file() && e.path().extension() == ".json") cards.push_back(e.path());
  }
  std::sort(cards.begin(), cards.end());
  std::vector<std::shared_ptr<const ServedModel>> models;
  for (const fs::path& path : cards) {
    std::ifstream in(path);
    std::stringstream text;
    text << in.rdbuf();
    absl::StatusOr<ModelCard> card = parseModelCard(text.str());
    if (!card.ok()) return absl::InvalidArgumentError(absl::StrCat(path.string(), ": ", card.status().message()));
    absl::StatusOr<nn::MeshModel> model = nn::loadModel((path.parent_path() / card->package).string());
    if (!model.ok()) {
      return absl::Status(model.status().code(), absl::StrCat(path.string(), ": ", model.status().message()));
    }
    auto served = std::make_shared<ServedModel>();
    served->card = *card;
    served->model = *model;
    served->model->eval();
    for (const auto& p : served->model->parameters()) served->parameters += p.numel();
    models.push_back(std::move(served));
  }
  return std::make_unique<ModelRegistry>(std::move(models));
}

ModelRegistry::ModelRegistry(std::vector<std::shared_ptr<const ServedModel>> models) : models_(std::move(models)) {}

absl::StatusOr<std::shared_ptr<const ServedModel>> ModelRegistry::find(const std::string& name) const {
  for (const auto& m : models_) {
    if (m->card.name == name) return m;
  }
  std::vector<std::string> names;
  for (const auto& m : models_) names.push_back(m->card.name);
  return absl::NotFoundError(absl::StrCat("unknown model ", geometry::quoteInput(name, 80), "; the server has ",
                                          names.empty() ? "no models" : absl::StrJoin(names, ", ")));
}

bool ModelRegistry::isDefault(const ServedModel& model) const {
  int of_task = 0;
  bool any_marked = false;
  for (const auto& m : models_) {
    if (m->card.task != model.card.task) continue;
    ++of_task;
    any_marked |= m->card.is_default;
  }
  return any_marked ? model.card.is_default : of_task == 1;
}

absl::StatusOr<std::shared_ptr<const ServedModel>> ModelRegistry::resolve(const std::string& name,
                                                                          ModelTask task) const {
  if (!name.empty()) {
    absl::StatusOr<std::shared_ptr<const ServedModel>> m = find(name);
    if (!m.ok()) return m;
    if ((*m)->card.task != task) {
      return absl::InvalidArgumentError(absl::StrCat("model \"", name, "\" is a ", toString((*m)->card.task),
                                                     " model; this request needs a ", toString(task), " model"));
    }
    return m;
  }
  for (const auto& m : models_) {
    if (m->card.task == task && isDefault(*m)) return m;
  }
  return absl::NotFoundError(absl::StrCat("no default ", toString(task), " model is loaded; name one with \"model\""));
}

}  // namespace meshattn::tasks
