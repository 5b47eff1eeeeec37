#include "worker/tasks/task_codec.h"

#include <cstring>

#include "absl/strings/str_cat.h"
#include "nlohmann/json.hpp"

namespace meshattn::tasks {
namespace {

using nlohmann::json;

const char* modeName(geometry::OperatorMode m) { return m == geometry::OperatorMode::kRobust ? "robust" : "strict"; }

const char* kindName(DescriptorKind k) {
  switch (k) {
    case DescriptorKind::kExactHks:
      return "exact_hks";
    case DescriptorKind::kPredictedHks:
      return "predicted_hks";
    case DescriptorKind::kCanonicalSignals:
      return "canonical_signals";
    case DescriptorKind::kFeatures:
      return "features";
  }
  return "exact_hks";
}

json operatorsJson(const OperatorRequest& o) {
  return {{"mode", modeName(o.mode)}, {"eigenpairs", o.eigenpairs}, {"eigenpairs_as_needed", o.eigenpairs_as_needed}};
}

struct SpecReader {
  const json& j;
  template <typename T>
  T get(const char* field) const {
    auto it = j.find(field);
    if (it == j.end()) throw std::invalid_argument(absl::StrCat("field \"", field, "\" is missing"));
    try {
      return it->template get<T>();
    } catch (const json::exception&) {
      throw std::invalid_argument(absl::StrCat("field \"", field, "\" has the wrong type"));
    }
  }
  // A mesh by id, with the upload id under "<field>_upload" when the request named one.
  MeshRef mesh(const char* field) const {
    MeshRef ref{get<std::string>(field), nullptr};
    if (j.contains(absl::StrCat(field, "_upload")))
      ref.upload_id = get<std::string>(absl::StrCat(field, "_upload").c_str());
    return ref;
  }
  OperatorRequest operators() const {
    SpecReader o{j.at("operators")};
    OperatorRequest r;
    const std::string mode = o.get<std::string>("mode");
    if (mode != "strict" && mode != "robust") throw std::invalid_argument("field \"operators.mode\" is unknown");
    r.mode = mode == "robust" ? geometry::OperatorMode::kRobust : geometry::OperatorMode::kStrict;
    r.eigenpairs = o.get<int>("eigenpairs");
    r.eigenpairs_as_needed = o.get<bool>("eigenpairs_as_needed");
    return r;
  }
};

DescriptorKind parseKind(const std::string& s) {
  for (DescriptorKind k : {DescriptorKind::kExactHks, DescriptorKind::kPredictedHks, DescriptorKind::kCanonicalSignals,
                           DescriptorKind::kFeatures}) {
    if (s == kindName(k)) return k;
  }
  throw std::invalid_argument("field \"kind\" is unknown");
}

TaskSpec specFromJson(const json& j) {
  const SpecReader r{j};
  const std::string task = r.get<std::string>("task");
  if (task == "compute_operators") {
    return ComputeOperatorsTask{r.mesh("mesh"), r.operators(), r.get<bool>("return_eigenvalues")};
  }
  if (task == "describe") {
    return DescribeTask{r.mesh("mesh"),
                        parseKind(r.get<std::string>("kind")),
                        r.get<std::string>("model"),
                        r.get<int>("hks_times"),
                        r.get<bool>("hks_scaled"),
                        r.operators()};
  }
  if (task == "deform") {
    return DeformTask{r.mesh("mesh"), r.get<std::vector<float>>("pose"), r.get<std::string>("model"), r.operators()};
  }
  if (task == "correspond") {
    return CorrespondTask{r.mesh("source"),       r.mesh("target"),        r.get<std::string>("model"),
                          r.get<bool>("use_hks"), r.get<int>("hks_times"), r.operators()};
  }
  throw std::invalid_argument("field \"task\" is unknown");
}

void appendRaw(std::string& out, const void* data, size_t bytes) { out.append(static_cast<const char*>(data), bytes); }

}  // namespace

std::string encodeTaskSpec(const TaskSpec& spec) {
  json j = std::visit(
      [](const auto& t) -> json {
        using T = std::decay_t<decltype(t)>;
        if constexpr (std::is_same_v<T, ComputeOperatorsTask>) {
          return {{"mesh", t.mesh.id},
                  {"return_eigenvalues", t.return_eigenvalues},
                  {"operators", operatorsJson(t.operators)}};
        } else if constexpr (std::is_same_v<T, DescribeTask>) {
          return {{"mesh", t.mesh.id},        {"kind", kindName(t.kind)},   {"model", t.model},
                  {"hks_times", t.hks_times}, {"hks_scaled", t.hks_scaled}, {"operators", operatorsJson(t.operators)}};
        } else if constexpr (std::is_same_v<T, DeformTask>) {
          return {{"mesh", t.mesh.id}, {"pose", t.pose}, {"model", t.model}, {"operators", operatorsJson(t.operators)}};
        } else {
          return {{"source", t.source.id}, {"target", t.target.id},    {"model", t.model},
                  {"use_hks", t.use_hks},  {"hks_times", t.hks_times}, {"operators", operatorsJson(t.operators)}};
        }
      },
      spec);
  j["task"] = taskKindName(spec);
  std::visit(
      [&](const auto& t) {
        if constexpr (std::is_same_v<std::decay_t<decltype(t)>, CorrespondTask>) {
          if (!t.source.upload_id.empty()) j["source_upload"] = t.source.upload_id;
          if (!t.target.upload_id.empty()) j["target_upload"] = t.target.upload_id;
        } else {
          if (!t.mesh.upload_id.empty()) j["mesh_upload"] = t.mesh.upload_id;
        }
      },
      spec);
  return j.dump();
}

absl::StatusOr<TaskSpec> decodeTaskSpec(std::string_view text) {
  json j = json::parse(text.begin(), text.end(), nullptr, /*allow_exceptions=*/false);
  if (!j.is_object()) return absl::InvalidArgumentError("a task spec must be a JSON object");
  try {
    return specFromJson(j);
  } catch (const std::invalid_argument& e) {
    return absl::InvalidArgumentError(absl::StrCat("task spec: ", e.what()));
  } catch (const json::exception& e) {
    return absl::InvalidArgumentError(absl::StrCat("task spec: ", e.what()));
  }
}

std::string encodeTaskResult(const TaskResult& r) {
  json arrays = json::array();
  for (const ResultArray& a : r.arrays) {
    arrays.push_back({{"name", a.name},
                      {"rows", a.rows},
                      {"columns", a.columns},
                      {"values", a.values.size()},
                      {"indices", a.indices.size()}});
  }
  const json header = {{"arrays", arrays},
                       {"mesh_id", r.mesh_id},
                       {"model", r.model},
                       {"operators_cached", r.operators_cached},
                       {"operator_tiers", r.operator_tiers},
                       {"operator_tiers_computed", r.operator_tiers_computed},
                       {"operator_stages", r.operator_stages.seconds},
                       {"operator_seconds", r.operator_seconds},
                       {"model_seconds", r.model_seconds},
                       {"compute_seconds", r.compute_seconds},
                       {"num_vertices", r.num_vertices},
                       {"num_faces", r.num_faces},
                       {"eigenvalues", r.eigenvalues},
                       {"scalars", r.scalars}};
  const std::string text = header.dump();
  std::string out;
  const uint64_t length = text.size();
  appendRaw(out, &length, sizeof length);
  out += text;
  for (const ResultArray& a : r.arrays) {
    appendRaw(out, a.values.data(), a.values.size() * sizeof(float));
    appendRaw(out, a.indices.data(), a.indices.size() * sizeof(int64_t));
  }
  return out;
}

absl::StatusOr<TaskResult> decodeTaskResult(std::string_view bytes) {
  uint64_t length = 0;
  if (bytes.size() < sizeof length) return absl::DataLossError("a task result is truncated");
  std::memcpy(&length, bytes.data(), sizeof length);
  if (length > bytes.size() - sizeof length) return absl::DataLossError("a task result's header is truncated");
  const std::string_view text = bytes.substr(sizeof length, length);
  json h = json::parse(text.begin(), text.end(), nullptr, false);
  if (!h.is_object()) return absl::DataLossError("a task result's header is not JSON");
  TaskResult r;
  size_t at = sizeof length + length;
  try {
    for (const json& a : h.at("arrays")) {
      ResultArray out{a.at("name").get<std::string>(), a.at("rows").get<int64_t>(), a.at("columns").get<int>(), {}, {}};
      const uint64_t values = a.at("values").get<uint64_t>(), indices = a.at("indices").get<uint64_t>();
      const uint64_t need = values * sizeof(float) + indices * sizeof(int64_t);
      if (values > bytes.size() || indices > bytes.size() || need > bytes.size() - at) {
        return absl::DataLossError(absl::StrCat("a task result's array \"", out.name, "\" is truncated"));
      }
      out.values.resize(values);
      out.indices.resize(indices);
      std::memcpy(out.values.data(), bytes.data() + at, values * sizeof(float));
      std::memcpy(out.indices.data(), bytes.data() + at + values * sizeof(float), indices * sizeof(int64_t));
      at += need;
      r.arrays.push_back(std::move(out));
    }
    r.mesh_id = h.at("mesh_id").get<std::string>();
    r.model = h.at("model").get<std::string>();
    r.operators_cached = h.at("operators_cached").get<bool>();
    // Results stored before the tiers were recorded have none.
    r.operator_tiers = h.value("operator_tiers", std::vector<std::string>{});
    r.operator_tiers_computed = h.value("operator_tiers_computed", std::vector<std::string>{});
    r.operator_stages.seconds = h.at("operator_stages").get<std::map<std::string, double>>();
    r.operator_seconds = h.at("operator_seconds").get<double>();
    r.model_seconds = h.at("model_seconds").get<double>();
    r.compute_seconds = h.at("compute_seconds").get<double>();
    r.num_vertices = h.at("num_vertices").get<int64_t>();
    r.num_faces = h.at("num_faces").get<int64_t>();
    r.eigenvalues = h.at("eigenvalues").get<std::vector<double>>();
    r.scalars = h.at("scalars").get<std::map<std::string, double>>();
  } catch (const json::exception& e) {
    return absl::DataLossError(absl::StrCat("a task result's header is malformed: ", e.what()));
  }
  if (at != bytes.size()) return absl::DataLossError("a task result has trailing bytes");
  return r;
}

}  // namespace meshattn::tasks
