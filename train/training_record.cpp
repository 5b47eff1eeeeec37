#include "train/training_record.h"

#include <cmath>
#include <sstream>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace meshattn::train {
namespace {

using nlohmann::json;

std::map<std::string, double> metricsFrom(const json& j) {
  std::map<std::string, double> m;
  for (const auto& [k, v] : j.items()) m[k] = v.is_number() ? v.get<double>() : NAN;
  return m;
}

// Reads j[key] into *out; the error names the field.
template <typename T>
absl::Status read(const json& j, const char* key, T* out) {
  if (!j.contains(key)) return absl::InvalidArgumentError(absl::StrCat("training record: no \"", key, "\""));
  try {
    *out = j.at(key).get<T>();
  } catch (const json::exception&) {
    return absl::InvalidArgumentError(absl::StrCat("training record: \"", key, "\" has the wrong type"));
  }
  return absl::OkStatus();
}

// The record's required top-level fields with their JSON names, declared once: writing and
// reading walk this list.
template <typename Record, typename Visit>
void visitFields(Record& r, Visit&& visit) {
  visit("command", r.command);
  visit("seed", r.seed);
  visit("steps", r.steps);
  visit("best_step", r.best_step);
  visit("batch_meshes", r.batch_meshes);
  visit("threads", r.threads);
  visit("parameters", r.parameters);
  visit("architecture", r.architecture);
  visit("training_seconds", r.training_seconds);
  visit("meshes_per_second", r.meshes_per_second);
  visit("data_seconds", r.data_seconds);
  visit("config", r.config);
}

}  // namespace

json metricsToJson(const std::map<std::string, double>& m) {
  json j = json::object();
  for (const auto& [k, v] : m) j[k] = std::isfinite(v) ? json(v) : json(nullptr);
  return j;
}

std::string trainingRecordToJson(const TrainingRecord& r) {
  json t;
  t["record_version"] = TrainingRecord::kVersion;
  visitFields(r, [&](const char* key, const auto& value) { t[key] = value; });
  t["skipped_steps"] = r.skipped_steps;
  t["data"] = {{"source", r.data.source},
               {"seed", r.data.seed},
               {"max_angle_degrees", r.data.max_angle_degrees},
               {"vary_shape", r.data.vary_shape},
               {"arbitrary_source", r.data.arbitrary_source},
               {"partial_fraction", r.data.partial_fraction}};
  t["split"] = {{"train", r.split.train}, {"validation", r.split.validation}, {"test", r.split.test}};
  if (r.skipped_meshes > 0) t["skipped_meshes"] = r.skipped_meshes;
  if (!r.signal_targets_sha256.empty()) t["signal_targets_sha256"] = r.signal_targets_sha256;
  t["validation_metrics"] = metricsToJson(r.validation_metrics);
  t["test_metrics"] = metricsToJson(r.test_metrics);
  t["test_examples"] = json::array();
  for (const TrainingRecord::Example& e : r.test_examples) {
    t["test_examples"].push_back({{"label", e.label}, {"metrics", metricsToJson(e.metrics)}});
  }
  if (!r.test_scores.empty()) {
    t["test_scores"] = json::array();
    for (const TrainingRecord::Score& e : r.test_scores) {
      t["test_scores"].push_back({{"label", e.label},
                                  {"variant", e.variant},
                                  {"instance", e.instance},
                                  {"metrics", metricsToJson(e.metrics)}});
    }
  }
  return t.dump();
}

absl::StatusOr<TrainingRecord> parseTrainingRecord(const std::string& text) {
  const json t = json::parse(text, nullptr, false);
  if (t.is_discarded() || !t.is_object()) return absl::InvalidArgumentError("training record: not a JSON object");
  int version = 1;
  if (t.contains("record_version")) {
    if (absl::Status s = read(t, "record_version", &version); !s.ok()) return s;
  }
  if (version < 1 || version > TrainingRecord::kVersion) {
    return absl::InvalidArgumentError(
        absl::StrCat("training record: version ", version, " is not known (newest ", TrainingRecord::kVersion, ")"));
  }
  TrainingRecord r;
  absl::Status status;
  visitFields(r, [&](const char* key, auto& value) {
    if (status.ok()) status = read(t, key, &value);
  });
  if (!status.ok()) return status;
  json data, split, validation, test, examples;
  for (absl::Status s : {read(t, "data", &data), read(t, "split", &split), read(t, "validation_metrics", &validation),
                         read(t, "test_metrics", &test), read(t, "test_examples", &examples)}) {
    if (!s.ok()) return s;
  }
  for (absl::Status s :
       {read(data, "source", &r.data.source), read(data, "seed", &r.data.seed),
        read(data, "max_angle_degrees", &r.data.max_angle_degrees), read(data, "vary_shape", &r.data.vary_shape),
        read(data, "arbitrary_source", &r.data.arbitrary_source),
        read(data, "partial_fraction", &r.data.partial_fraction), read(split, "train", &r.split.train),
        read(split, "validation", &r.split.validation), read(split, "test", &r.split.test)}) {
    if (!s.ok()) return s;
  }
  if (t.contains("skipped_steps")) {  // absent from records made before the trainer skipped steps
    if (absl::Status s = read(t, "skipped_steps", &r.skipped_steps); !s.ok()) return s;
  }
  if (t.contains("skipped_meshes")) {
    if (absl::Status s = read(t, "skipped_meshes", &r.skipped_meshes); !s.ok()) return s;
  }
  if (t.contains("signal_targets_sha256")) {
    if (absl::Status s = read(t, "signal_targets_sha256", &r.signal_targets_sha256); !s.ok()) return s;
  }
  r.validation_metrics = metricsFrom(validation);
  r.test_metrics = metricsFrom(test);
  for (const json& e : examples) {
    TrainingRecord::Example x;
    json metrics;
    for (absl::Status s : {read(e, "label", &x.label), read(e, "metrics", &metrics)}) {
      if (!s.ok()) return s;
    }
    x.metrics = metricsFrom(metrics);
    r.test_examples.push_back(std::move(x));
  }
  json scores = json::array();
  if (t.contains("test_scores")) {
    if (absl::Status s = read(t, "test_scores", &scores); !s.ok()) return s;
  }
  for (const json& e : scores) {
    TrainingRecord::Score x;
    json metrics;
    for (absl::Status s : {read(e, "label", &x.label), read(e, "variant", &x.variant), read(e, "instance", &x.instance),
                           read(e, "metrics", &metrics)}) {
      if (!s.ok()) return s;
    }
    x.metrics = metricsFrom(metrics);
    r.test_scores.push_back(std::move(x));
  }
  return r;
}

absl::StatusOr<TrainingRecord> trainingRecordOf(const tasks::ModelCard& card) {
  if (card.training_json.empty()) {
    return absl::FailedPreconditionError(absl::StrCat("model ", card.name, " has no training record in its card"));
  }
  absl::StatusOr<TrainingRecord> r = parseTrainingRecord(card.training_json);
  if (!r.ok()) return absl::InvalidArgumentError(absl::StrCat(card.name, ": ", r.status().message()));
  return r;
}

std::string markdownCard(const tasks::ModelCard& card, const TrainingRecord& r) {
  std::ostringstream md;
  md << "# " << card.name << " (version " << card.version << ")\n\n" << card.description << "\n\n";
  md << "| | |\n|---|---|\n";
  md << "| task | " << tasks::toString(card.task) << " |\n";
  md << "| architecture | " << r.architecture << " |\n";
  md << "| parameters | " << r.parameters << " |\n";
  md << "| data | " << r.data.source << " |\n";
  md << "| split | " << r.split.train << " train / " << r.split.validation << " validation / " << r.split.test
     << " test |\n";
  md << "| steps | " << r.steps << " (best validation at step " << r.best_step << "), batches of " << r.batch_meshes
     << " meshes |\n";
  md << "| seeds | training " << r.seed << ", data " << r.data.seed << " |\n";
  if (!r.signal_targets_sha256.empty()) md << "| signal targets | SHA-256 " << r.signal_targets_sha256 << " |\n";
  md << absl::StrFormat("| wall time | %.0f s training (%.2f meshes/s forward and backward), %.0f s data |\n",
                        r.training_seconds, r.meshes_per_second, r.data_seconds);
  md << "| threads | " << r.threads << " |\n\n";
  md << "Reproduce (from the repository root, after `scripts/fetch-data`):\n\n```\n" << r.command << "\n```\n\n";
  auto table = [&](const char* title, const std::map<std::string, double>& m) {
    md << "## " << title << "\n\n| metric | value |\n|---|---|\n";
    for (const auto& [k, v] : m) {
      if (std::isfinite(v)) md << absl::StrFormat("| %s | %.6g |\n", k, v);
    }
    md << "\n";
  };
  table("Validation metrics", r.validation_metrics);
  table("Test metrics (held-out poses, shapes or meshes)", r.test_metrics);
  md << "## Config\n\n```json\n" << r.config.dump(2) << "\n```\n";
  return md.str();
}

}  // namespace meshattn::train
