#include "worker/tasks/task_runner.h"

#include <omp.h>
#include <torch/torch.h>

#include <algorithm>
#include <chrono>

#include "absl/strings/str_cat.h"
#include "worker/geometry/geometry_error.h"
#include "worker/geometry/heat_kernel_signature.h"
#include "worker/geometry/scoped_omp_threads.h"
#include "worker/runtime/memory_limit.h"
#include "worker/runtime/status_details.h"
#include "worker/tasks/model_inputs.h"
#include "worker/tasks/nearest_neighbors.h"

namespace meshattn::tasks {

namespace {

using geometry::GeometryError;
using geometry::GeometryErrorKind;

double secondsSince(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

// [rows, cols] float tensor -> a result array.
ResultArray floatArray(std::string name, const torch::Tensor& t) {
  const torch::Tensor c = t.to(torch::kFloat32).contiguous();
  ResultArray a;
  a.name = std::move(name);
  a.rows = c.size(0);
  a.columns = c.dim() == 2 ? int(c.size(1)) : 1;
  a.values.assign(c.data_ptr<float>(), c.data_ptr<float>() + c.numel());
  return a;
}

ResultArray indexArray(std::string name, const torch::Tensor& t) {
  const torch::Tensor c = t.to(torch::kInt64).contiguous();
  ResultArray a;
  a.name = std::move(name);
  a.rows = c.size(0);
  a.columns = 1;
  a.indices.assign(c.data_ptr<int64_t>(), c.data_ptr<int64_t>() + c.numel());
  return a;
}

// The mesh a result reports on.
void setMesh(TaskResult* r, const std::string& id, const geometry::OperatorSet& ops) {
  r->mesh_id = id;
  r->num_vertices = ops.num_vertices;
  r->num_faces = ops.faces.rows();
}

absl::Status requireEigenpairs(const geometry::OperatorSet& ops, const char* what) {
  if (ops.eigenbasis.values.size() >= 2) return absl::OkStatus();
  return absl::InvalidArgumentError(absl::StrCat(what, " needs eigenpairs: set operators.eigenpairs >= 2"));
}

// log HKS standardised by the reference's column statistics: comparable across meshes, local
// (so partial meshes keep their values).
std::pair<torch::Tensor, torch::Tensor> hksFeatures(const geometry::OperatorSet& source,
                                                    const geometry::OperatorSet& target, int times_count) {
  const Eigen::VectorXd times = geometry::hksTimes(source.eigenbasis.values, times_count);
  torch::Tensor s = nn::toTensor(geometry::heatKernelSignature(source.eigenbasis, times)).clamp_min(1e-30).log();
  torch::Tensor t = nn::toTensor(geometry::heatKernelSignature(target.eigenbasis, times)).clamp_min(1e-30).log();
  const torch::Tensor mean = s.mean(0, true);
  const torch::Tensor std = s.std(0, true, true).clamp_min(1e-12);
  return {(s - mean) / std, (t - mean) / std};
}

// Appends `name` unless present (a Correspond reads the same tiers of two meshes).
void addName(std::vector<std::string>& names, const std::string& name) {
  if (std::find(names.begin(), names.end(), name) == names.end()) names.push_back(name);
}

}  // namespace

geometry::OperatorOptions operatorOptions(const OperatorRequest& request) {
  geometry::OperatorOptions o;
  o.mode = request.mode;
  o.eigen.k = request.eigenpairs;
  return o;
}

TaskRunner::TaskRunner(cache::OperatorCache& cache, const ModelRegistry& models, TaskRunnerOptions options)
    : cache_(cache),
      models_(models),
      options_(options),
      memory_budget_(options.memory_budget_bytes > 0 ? options.memory_budget_bytes
                                                     : runtime::defaultMemoryBudgetBytes()) {}

int64_t TaskRunner::estimatePeakBytes(const TaskSpec& spec) const {
  const OperatorRequest request = neededOperators(spec);
  const geometry::OperatorOptions o = operatorOptionsFor(spec);
  // Whether a network runs (every task but operators, exact HKS and HKS correspondence).
  bool model = true;
  if (std::holds_alternative<ComputeOperatorsTask>(spec)) model = false;
  if (const auto* t = std::get_if<DescribeTask>(&spec)) model = t->kind != DescriptorKind::kExactHks;
  if (const auto* t = std::get_if<CorrespondTask>(&spec)) model = !t->use_hks;
  // A finished operator set (eigenvectors, sparse operators, frames) and its inputs and outputs.
  auto keptBytes = [&](const MeshRef& m) -> int64_t {
    return m.mesh ? m.mesh->numVertices() * (8 * std::max(request.eigenpairs, 0) + 600) : 0;
  };
  // The operators are computed first (the eigensolver's peak), then the network runs over the kept
  // set: 128 float32 channels with about 8 tensors of them alive at once (attention is chunked),
  // and 3 more while the register-tile attention holds its packed copies of q, k and v.
  auto meshBytes = [&](const MeshRef& m) -> int64_t {
    if (!m.mesh) return 0;
    const int64_t n = m.mesh->numVertices(), f = m.mesh->numFaces();
    const int64_t network = model ? n * 128 * 4 * 11 : 0;
    return std::max(geometry::estimateOperatorPeakBytes(n, f, o), keptBytes(m) + network);
  };
  if (const auto* t = std::get_if<CorrespondTask>(&spec)) {
    // One mesh after the other; the first's operators stay while the second's are computed, then
    // the search runs over both meshes' features.
    const int64_t references = t->source.mesh ? t->source.mesh->numVertices() : 0;
    return std::max(meshBytes(t->source), keptBytes(t->source) + meshBytes(t->target)) +
           nearestNeighborScratchBytes(references);
  }
  return std::visit(
      [&](const auto& t) -> int64_t {
        using T = std::decay_t<decltype(t)>;
        if constexpr (std::is_same_v<T, CorrespondTask>) {
          return 0;
        } else {
          return meshBytes(t.mesh);
        }
      },
      spec);
}

int64_t TaskRunner::reservationBytes(const pool::Job& job) { return estimatePeakBytes(job.spec()); }

std::shared_ptr<const ServedModel> TaskRunner::modelOf(const TaskSpec& spec) const {
  const std::string* name = nullptr;
  ModelTask task = ModelTask::kSignals;
  if (const auto* t = std::get_if<DescribeTask>(&spec); t && t->kind != DescriptorKind::kExactHks) {
    name = &t->model;
    task = t->kind == DescriptorKind::kPredictedHks ? ModelTask::kHks : ModelTask::kSignals;
  } else if (const auto* t = std::get_if<DeformTask>(&spec)) {
    name = &t->model;
    task = ModelTask::kDeform;
  } else if (const auto* t = std::get_if<CorrespondTask>(&spec); t && !t->use_hks) {
    name = &t->model;
  }
  if (!name) return nullptr;
  absl::StatusOr<std::shared_ptr<const ServedModel>> m = models_.resolve(*name, task);
  return m.ok() ? *m : nullptr;  // validate names the problem
}

OperatorRequest TaskRunner::neededOperators(const TaskSpec& spec) const {
  OperatorRequest r = std::visit([](const auto& t) { return t.operators; }, spec);
  if (!r.eigenpairs_as_needed) return r;
  // The task's model, when it runs one: eigenpairs are the model's need then, the task's own
  // otherwise (operators, exact HKS and HKS correspondence use them).
  const std::shared_ptr<const ServedModel> m = modelOf(spec);
  if (m && !m->needsEigenpairs()) r.eigenpairs = 0;
  return r;
}

geometry::OperatorOptions TaskRunner::operatorOptionsFor(const TaskSpec& spec) const {
  geometry::OperatorOptions o = operatorOptions(neededOperators(spec));
  if (std::holds_alternative<ComputeOperatorsTask>(spec)) return o;
  const std::shared_ptr<const ServedModel> m = modelOf(spec);
  const std::vector<geometry::OperatorTier> tiers =
      m ? m->operatorTiers() : std::vector<geometry::OperatorTier>{geometry::OperatorTier::kIntrinsic};
  o.vertex_operators = std::count(tiers.begin(), tiers.end(), geometry::OperatorTier::kVertex) > 0;
  return o;
}

void TaskRunner::forgetMesh(const std::string& mesh_id) { cache_.forgetMesh(mesh_id); }

absl::Status TaskRunner::validate(const TaskSpec& spec) const {
  if (absl::Status s = validateFields(spec); !s.ok()) return s;
  const int64_t need = estimatePeakBytes(spec);
  if (need > memory_budget_) {
    return absl::ResourceExhaustedError(absl::StrCat(
        "the task needs about ", runtime::formatBytes(need), " of memory (its meshes' operators with ",
        neededOperators(spec).eigenpairs, " eigenpairs and the network), over the memory budget of ",
        runtime::formatBytes(memory_budget_), " (memory_budget_bytes): use fewer eigenpairs or a smaller mesh"));
  }
  return absl::OkStatus();
}

absl::StatusOr<TaskResult> TaskRunner::execute(pool::Job& job) {
  if (options_.before_task) options_.before_task();
  return run(job.spec(), job.progress());
}

void TaskRunner::prepareThread(int threads) {
  at::get_num_threads();  // LibTorch's per-thread lazy init first, so it does not override ours
  omp_set_num_threads(std::max(1, threads));
}

absl::Status TaskRunner::validateFields(const TaskSpec& spec) const {
  const OperatorRequest ops = neededOperators(spec);
  if (ops.eigenpairs < 0 || ops.eigenpairs > options_.max_eigenpairs) {
    return runtime::invalidField("operators.eigenpairs",
                                 absl::StrCat(ops.eigenpairs, " is outside [0, ", options_.max_eigenpairs, "]"));
  }
  auto needModel = [&](const std::string& name, ModelTask task, const char* field) -> absl::Status {
    absl::StatusOr<std::shared_ptr<const ServedModel>> m = models_.resolve(name, task);
    if (!m.ok()) {
      return runtime::withField(absl::Status(m.status().code(), absl::StrCat(field, ": ", m.status().message())),
                                field);
    }
    if ((*m)->model->config.backbone == nn::Backbone::kDiffusionNet && ops.eigenpairs < 2) {
      return runtime::invalidField("operators.eigenpairs", absl::StrCat("model \"", (*m)->card.name,
                                                                        "\" is a DiffusionNet and needs eigenpairs"));
    }
    if ((*m)->model->config.input == nn::InputFeatures::kHks && ops.eigenpairs < 2) {
      return runtime::invalidField(
          "operators.eigenpairs", absl::StrCat("model \"", (*m)->card.name, "\" takes HKS input and needs eigenpairs"));
    }
    return absl::OkStatus();
  };
  auto needMesh = [](const MeshRef& m, const char* field) -> absl::Status {
    if (!m.mesh) return runtime::invalidField(field, "no mesh");
    return absl::OkStatus();
  };
  if (const auto* t = std::get_if<ComputeOperatorsTask>(&spec)) return needMesh(t->mesh, "mesh_id");
  if (const auto* t = std::get_if<DescribeTask>(&spec)) {
    if (absl::Status s = needMesh(t->mesh, "mesh_id"); !s.ok()) return s;
    switch (t->kind) {
      case DescriptorKind::kExactHks:
        if (t->hks_times < 1 || t->hks_times > options_.max_hks_times) {
          return runtime::invalidField("hks_times",
                                       absl::StrCat(t->hks_times, " is outside [1, ", options_.max_hks_times, "]"));
        }
        if (ops.eigenpairs < 2) return runtime::invalidField("operators.eigenpairs", "exact HKS needs at least 2");
        return absl::OkStatus();
      case DescriptorKind::kPredictedHks:
        return needModel(t->model, ModelTask::kHks, "model");
      case DescriptorKind::kCanonicalSignals:
      case DescriptorKind::kFeatures:
        return needModel(t->model, ModelTask::kSignals, "model");
    }
  }
  if (const auto* t = std::get_if<DeformTask>(&spec)) {
    if (absl::Status s = needMesh(t->mesh, "mesh_id"); !s.ok()) return s;
    if (absl::Status s = needModel(t->model, ModelTask::kDeform, "model"); !s.ok()) return s;
    const auto model = *models_.resolve(t->model, ModelTask::kDeform);
    const int64_t want = model->poseLength();
    if (int64_t(t->pose.size()) != want) {
      return runtime::invalidField(
          "pose", absl::StrCat("model \"", model->card.name, "\" takes ", want, " pose values (", want / 3,
                               " joints x 3), got ", t->pose.size()));
    }
    for (size_t i = 0; i < t->pose.size(); ++i) {
      if (!std::isfinite(t->pose[i])) return runtime::invalidField("pose", absl::StrCat("value ", i, " is not finite"));
    }
    return absl::OkStatus();
  }
  const auto& t = std::get<CorrespondTask>(spec);
  if (absl::Status s = needMesh(t.source, "source_mesh_id"); !s.ok()) return s;
  if (absl::Status s = needMesh(t.target, "target_mesh_id"); !s.ok()) return s;
  if (t.use_hks) {
    if (ops.eigenpairs < 2) return runtime::invalidField("operators.eigenpairs", "HKS features need at least 2");
    if (t.hks_times < 1 || t.hks_times > options_.max_hks_times) {
      return runtime::invalidField("hks_times",
                                   absl::StrCat(t.hks_times, " is outside [1, ", options_.max_hks_times, "]"));
    }
    return absl::OkStatus();
  }
  return needModel(t.model, ModelTask::kSignals, "model");
}

absl::StatusOr<TaskResult> TaskRunner::run(const TaskSpec& spec, const geometry::Progress& progress) {
  if (absl::Status s = validate(spec); !s.ok()) return s;
  const auto start = std::chrono::steady_clock::now();
  try {
    torch::NoGradGuard no_grad;
    absl::StatusOr<TaskResult> result = std::visit(
        [&](const auto& task) -> absl::StatusOr<TaskResult> {
          using T = std::decay_t<decltype(task)>;
          if constexpr (std::is_same_v<T, ComputeOperatorsTask>) return computeOperators(task, progress);
          if constexpr (std::is_same_v<T, DescribeTask>) return describe(task, progress);
          if constexpr (std::is_same_v<T, DeformTask>) return deform(task, progress);
          if constexpr (std::is_same_v<T, CorrespondTask>) return correspond(task, progress);
        },
        spec);
    if (result.ok()) result->compute_seconds = secondsSince(start);
    return result;
  } catch (const GeometryError& e) {
    return geometry::toStatus(e);
  } catch (const c10::Error& e) {
    return absl::InternalError(absl::StrCat("model: ", e.what_without_backtrace()));
  } catch (...) {
    return geometry::currentExceptionToStatus();  // bad_alloc: RESOURCE_EXHAUSTED
  }
}

absl::StatusOr<TaskRunner::Prepared> TaskRunner::operators(const MeshRef& mesh,
                                                           const geometry::OperatorOptions& options,
                                                           const geometry::Progress& progress, TaskResult* result) {
  const auto start = std::chrono::steady_clock::now();
  Prepared p;
  p.key = cache::toHex(cache::operatorKey(*mesh.mesh, options));
  {
    std::vector<geometry::OperatorTier> computed;
    absl::StatusOr<cache::OperatorSetPtr> got = cache_.get(*mesh.mesh, options, progress, &computed);
    if (!got.ok()) return got.status();
    p.ops = *got;
    // Cached unless this request computed a tier (another request's or process's work is a hit);
    // the stages reported are those of the tiers computed.
    const geometry::OperatorTimings& t = p.ops->timings;
    auto& s = result->operator_stages.seconds;
    for (geometry::OperatorTier tier : computed) {
      result->operators_cached = false;
      addName(result->operator_tiers_computed, geometry::tierName(tier));
      switch (tier) {
        case geometry::OperatorTier::kIntrinsic:
          s["laplacian"] += t.laplacian;
          s["mass"] += t.mass;
          s["face_gradient"] += t.face_gradient;
          break;
        case geometry::OperatorTier::kVertex:
          s["frames_gradients"] += t.frames_gradients;
          break;
        case geometry::OperatorTier::kEigenpairs:
          s["eigenpairs"] += t.eigenpairs;
          break;
      }
    }
  }
  for (geometry::OperatorTier tier : geometry::operatorTiers(options)) {
    addName(result->operator_tiers, geometry::tierName(tier));
  }
  result->operator_seconds += secondsSince(start);
  return p;
}

std::shared_ptr<const nn::MeshTensors> TaskRunner::tensorsFor(const MeshRef& mesh, const Prepared& prepared) {
  const std::string& key = prepared.key;
  {
    std::lock_guard<std::mutex> lock(tensors_mutex_);
    for (auto it = tensors_.begin(); it != tensors_.end(); ++it) {
      if (it->first == key) {
        tensors_.splice(tensors_.begin(), tensors_, it);
        return it->second;
      }
    }
  }
  // The networks see every mesh at unit area (model_inputs.h), so their outputs do not depend on its units.
  const Normalization n = unitAreaNormalization(*mesh.mesh, prepared.ops->M);
  auto tensors =
      std::make_shared<const nn::MeshTensors>(nn::makeMeshTensors(*mesh.mesh, *prepared.ops, n.scale, n.centre));
  std::lock_guard<std::mutex> lock(tensors_mutex_);
  tensors_.emplace_front(key, tensors);
  while (int(tensors_.size()) > std::max(0, options_.mesh_tensor_entries)) tensors_.pop_back();
  return tensors;
}

torch::Tensor TaskRunner::predict(const ServedModel& model, const MeshRef& mesh, const Prepared& prepared,
                                  const torch::Tensor& pose, const geometry::Progress& progress, TaskResult* result) {
  const auto start = std::chrono::steady_clock::now();
  const auto tensors = tensorsFor(mesh, prepared);
  nn::ModelInput input;
  input.mesh = tensors.get();
  input.features = modelFeatures(model.model->config, *mesh.mesh, *prepared.ops);
  input.pose = pose;
  nn::MeshModel network = model.model;  // shares the module; forward is read-only under NoGradGuard
  const geometry::ScopedOmpThreads threads(tensors->num_vertices < options_.single_thread_below_vertices ? 1 : 0);
  std::vector<nn::ModelOutput> out = network->forward({input}, progress);
  result->model_seconds += secondsSince(start);
  result->model = model.qualifiedName();
  return out[0].values;
}

absl::StatusOr<TaskResult> TaskRunner::computeOperators(const ComputeOperatorsTask& task,
                                                        const geometry::Progress& progress) {
  TaskResult r;
  absl::StatusOr<Prepared> prepared = operators(task.mesh, operatorOptionsFor(task), progress, &r);
  if (!prepared.ok()) return prepared.status();
  const Prepared& p = *prepared;
  setMesh(&r, task.mesh.id, *p.ops);
  if (task.return_eigenvalues) {
    r.eigenvalues.assign(p.ops->eigenbasis.values.data(),
                         p.ops->eigenbasis.values.data() + p.ops->eigenbasis.values.size());
  }
  r.scalars["eigenpairs"] = double(p.ops->eigenbasis.values.size());
  r.scalars["mean_edge_length"] = p.ops->meanEdgeLength();
  r.scalars["total_area"] = p.ops->face_areas.sum();
  r.scalars["mollification_epsilon"] = p.ops->mollification_epsilon;
  r.scalars["operator_bytes"] = double(p.ops->bytes());
  if (p.ops->eigenbasis.values.size() > 0) r.scalars["eigen_max_residual"] = p.ops->eigenbasis.max_residual;
  return r;
}

absl::StatusOr<TaskResult> TaskRunner::describe(const DescribeTask& task, const geometry::Progress& progress) {
  TaskResult r;
  absl::StatusOr<Prepared> prepared = operators(task.mesh, operatorOptionsFor(task), progress, &r);
  if (!prepared.ok()) return prepared.status();
  const Prepared& p = *prepared;
  setMesh(&r, task.mesh.id, *p.ops);
  progress.check("describe", 0.0);
  switch (task.kind) {
    case DescriptorKind::kExactHks: {
      if (absl::Status s = requireEigenpairs(*p.ops, "exact HKS"); !s.ok()) return s;
      const Eigen::VectorXd times = geometry::hksTimes(p.ops->eigenbasis.values, task.hks_times);
      geometry::HksOptions o;
      o.scaled = task.hks_scaled;
      r.arrays.push_back(floatArray("hks", nn::toTensor(geometry::heatKernelSignature(p.ops->eigenbasis, times, o))));
      for (int i = 0; i < times.size(); ++i) r.scalars[absl::StrCat("hks_time_", i)] = times[i];
      break;
    }
    case DescriptorKind::kPredictedHks: {
      const auto model = *models_.resolve(task.model, ModelTask::kHks);
      r.arrays.push_back(floatArray("hks", predict(*model, task.mesh, p, {}, progress, &r)));
      break;
    }
    case DescriptorKind::kCanonicalSignals:
    case DescriptorKind::kFeatures: {
      const auto model = *models_.resolve(task.model, ModelTask::kSignals);
      torch::Tensor y = predict(*model, task.mesh, p, {}, progress, &r);
      if (task.kind == DescriptorKind::kFeatures) {
        r.arrays.push_back(floatArray("features", normalizeRows(y)));
      } else {
        r.arrays.push_back(floatArray("signals", y));
      }
      break;
    }
  }
  return r;
}

absl::StatusOr<TaskResult> TaskRunner::deform(const DeformTask& task, const geometry::Progress& progress) {
  TaskResult r;
  absl::StatusOr<Prepared> prepared = operators(task.mesh, operatorOptionsFor(task), progress, &r);
  if (!prepared.ok()) return prepared.status();
  const Prepared& p = *prepared;
  setMesh(&r, task.mesh.id, *p.ops);
  const auto model = *models_.resolve(task.model, ModelTask::kDeform);
  const torch::Tensor pose =
      torch::from_blob(const_cast<float*>(task.pose.data()), {int64_t(task.pose.size())}, torch::kFloat32).clone();
  const torch::Tensor out = predict(*model, task.mesh, p, pose, progress, &r);
  if (model->model->config.head != nn::HeadType::kNjf) {
    r.arrays.push_back(floatArray("positions", out));
    return r;
  }
  const Normalization n = unitAreaNormalization(*task.mesh.mesh, p.ops->M);
  const geometry::Vertices V = denormalizePositions(out, n);
  r.arrays.push_back(floatArray("positions", nn::toTensor(V)));
  r.scalars["max_displacement"] = (V - task.mesh.mesh->V).rowwise().norm().maxCoeff();
  return r;
}

absl::StatusOr<TaskResult> TaskRunner::correspond(const CorrespondTask& task, const geometry::Progress& progress) {
  TaskResult r;
  const geometry::OperatorOptions needed = operatorOptionsFor(task);
  absl::StatusOr<Prepared> source = operators(task.source, needed, progress, &r);
  if (!source.ok()) return source.status();
  absl::StatusOr<Prepared> target = operators(task.target, needed, progress, &r);
  if (!target.ok()) return target.status();
  const Prepared &src = *source, &tgt = *target;
  setMesh(&r, task.target.id, *tgt.ops);
  torch::Tensor fs, ft;
  if (task.use_hks) {
    for (const Prepared* m : {&src, &tgt}) {
      if (absl::Status s = requireEigenpairs(*m->ops, "HKS correspondence"); !s.ok()) return s;
    }
    std::tie(fs, ft) = hksFeatures(*src.ops, *tgt.ops, task.hks_times);
  } else {
    const auto model = *models_.resolve(task.model, ModelTask::kSignals);
    fs = predict(*model, task.source, src, {}, progress, &r);
    ft = predict(*model, task.target, tgt, {}, progress, &r);
  }
  progress.check("correspond", 0.0);
  const auto start = std::chrono::steady_clock::now();
  const NearestNeighbors nn = nearestNeighbors(normalizeRows(ft), normalizeRows(fs), {}, progress);
  r.arrays.push_back(indexArray("source_vertex", nn.index));
  r.arrays.push_back(floatArray("distance", nn.distance.unsqueeze(1)));
  r.scalars["mean_distance"] = nn.distance.mean().item<double>();
  r.scalars["search_seconds"] = secondsSince(start);
  return r;
}

}  // namespace meshattn::tasks
