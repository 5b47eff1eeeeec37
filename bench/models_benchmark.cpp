#include "bench/models_benchmark.h"

#include <torch/torch.h>

#include <chrono>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <sstream>

#include "bench/diffusionnet_reference.h"
#include "bench/mesh_spec.h"
#include "bench/peak_memory.h"
#include "bench/stopwatch.h"
#include "worker/geometry/operator_set.h"
#include "worker/nn/mesh_tensors.h"
#include "worker/nn/model.h"
#include "worker/tasks/model_inputs.h"
#include "worker/tasks/model_registry.h"

namespace meshattn::bench {
namespace {

struct Variant {
  const char* name;
  const char* config;
  const char* reference;  // the variant this one adds attention to ("" for none)
};

// The configurations of the paper's runtime table, at its backbone (4 blocks x 128, xyz in): for
// high-frequency signals PoissonNet and PoissonNet + SA (one head of 126 channels after the last
// block, the paper's width), 64 outputs; for deformation PoissonNet with the pose concatenated to
// its input and PoissonNet + CA after every block (25 pose tokens), both with the NJF head; and
// DiffusionNet of the same width as the reference the speed work measures against.
const Variant kVariants[] = {
    {"poissonnet", R"({"blocks": 4, "width": 128, "out_channels": 64})", ""},
    {"poissonnet_sa",
     R"({"blocks": 4, "width": 128, "out_channels": 64, "self_attention_blocks": [3], "self_attention_width": 126})",
     "poissonnet"},
    {"poissonnet_concat", R"({"blocks": 4, "width": 128, "head": "njf", "concat_pose": true, "pose_joints": 25})", ""},
    {"poissonnet_ca",
     R"({"blocks": 4, "width": 128, "head": "njf", "cross_attention_blocks": [0, 1, 2, 3], "pose_joints": 25})",
     "poissonnet_concat"},
    {"diffusionnet", R"({"backbone": "diffusionnet", "blocks": 4, "width": 128, "out_channels": 64})", "poissonnet"},
};

// One variant's timings on a mesh: its parameter count, best of `repeats` forwards, peak memory
// above the inputs, and for DiffusionNet its reference formulation interleaved (so both see the
// same machine) with the outputs' largest relative difference. Appends "name":{...} to `line`
// with the ratio to its reference variant's time; records its time in `seconds`.
void timeVariant(const Variant& v, const nn::MeshTensors& tensors, const torch::Tensor& xyz, const torch::Tensor& pose,
                 int64_t vertices, std::map<std::string, double>& seconds, std::ostringstream& line) {
  torch::manual_seed(0);
  nn::MeshModel model(*nn::parseModelConfig(v.config));
  model->eval();
  const std::vector<nn::ModelInput> batch = {{&tensors, xyz, pose}};
  model->forward(batch);  // warm-up
  const bool diffusionnet = std::string(v.name) == "diffusionnet";
  std::unique_ptr<DiffusionNetReference> reference;
  double reference_best = 1e30, difference = 0;
  if (diffusionnet) {
    reference = std::make_unique<DiffusionNetReference>(model, tensors);
    const torch::Tensor expected = reference->forward(xyz);
    difference =
        (model->forward(batch)[0].values - expected).abs().max().item<double>() / expected.abs().max().item<double>();
  }
  double best = 1e30, peak = 0;
  const int repeats = vertices > 50000 ? 2 : diffusionnet ? 10 : 3;
  for (int r = 0; r < repeats; ++r) {
    if (reference) {
      const auto t = Clock::now();
      reference->forward(xyz);
      reference_best = std::min(reference_best, since(t));
    }
    PeakMemory memory;
    const auto t = Clock::now();
    {
      const auto out = model->forward(batch);
      best = std::min(best, since(t));
    }
    peak = std::max(peak, memory.stopMegabytes());
  }
  seconds[v.name] = best;
  int64_t parameters = 0;
  for (const auto& p : model->parameters()) parameters += p.numel();
  line << "\"" << v.name << "\":{\"parameters\":" << parameters << ",\"seconds\":" << best
       << ",\"peak_mb_above_inputs\":" << peak;
  if (seconds.count(v.reference)) line << ",\"vs_" << v.reference << "\":" << best / seconds[v.reference];
  if (reference) {
    line << ",\"reference_seconds\":" << reference_best << ",\"speedup_vs_reference\":" << reference_best / best
         << ",\"max_relative_difference\":" << difference;
  }
  line << "}";
}

// Best of `repeats` forwards of `model` on one input.
double bestForward(nn::MeshModel& model, const nn::ModelInput& input, int repeats) {
  model->eval();
  model->forward({input});  // warm-up
  double best = 1e30;
  for (int r = 0; r < repeats; ++r) {
    const auto t = Clock::now();
    const auto out = model->forward({input});
    best = std::min(best, since(t));
  }
  return best;
}

// The bundled models by name, each beside its attention-less partner in the same run.
int runNamedModels(const BenchOptions& options) {
  absl::StatusOr<std::unique_ptr<tasks::ModelRegistry>> registry = tasks::ModelRegistry::load(options.models_folder);
  if (!registry.ok()) {
    std::cerr << "meshattn-bench models: " << registry.status().message() << "\n";
    return 1;
  }
  for (const std::string& spec : options.meshes) {
    absl::StatusOr<geometry::SurfaceMesh> mesh = loadMeshSpec(spec);
    if (!mesh.ok()) {
      std::cerr << "meshattn-bench models: " << mesh.status().message() << "\n";
      return 1;
    }
    for (const std::string& name : options.models) {
      absl::StatusOr<std::shared_ptr<const tasks::ServedModel>> served = (*registry)->find(name);
      if (!served.ok()) {
        std::cerr << "meshattn-bench models: " << served.status().message() << "\n";
        return 1;
      }
      nn::MeshModel model = (*served)->model;
      const nn::ModelConfig& config = model->config;
      geometry::OperatorOptions o;
      o.eigen.k = config.backbone == nn::Backbone::kDiffusionNet || config.input == nn::InputFeatures::kHks ? 128 : 0;
      auto t = Clock::now();
      const geometry::OperatorSet ops = geometry::computeOperators(*mesh, o);
      const double operator_seconds = since(t);
      const nn::MeshTensors tensors = nn::makeMeshTensors(*mesh, ops);
      const torch::Tensor pose = torch::zeros({3 * config.pose_joints});
      const nn::ModelInput input{&tensors, tasks::modelFeatures(config, *mesh, ops), pose};
      nn::ModelConfig plain = config;
      plain.self_attention_blocks.clear();
      plain.cross_attention_blocks.clear();
      plain.concat_pose = plain.concat_pose || !config.cross_attention_blocks.empty();
      nn::MeshModel partner(plain);
      const int repeats = mesh->numVertices() > 50000 ? 1 : 3;
      const double seconds = bestForward(model, input, repeats), partner_seconds = bestForward(partner, input, repeats);
      std::cout << "{\"mesh\":\"" << spec << "\",\"vertices\":" << mesh->numVertices() << ",\"model\":\"" << name
                << "\",\"architecture\":\"" << (*served)->architecture() << "\",\"threads\":" << at::get_num_threads()
                << ",\"operator_eigenpairs\":" << o.eigen.k << ",\"operator_seconds\":" << operator_seconds
                << ",\"model_seconds\":" << seconds << ",\"partner_seconds\":" << partner_seconds
                << ",\"model_over_partner\":" << seconds / partner_seconds << "}" << std::endl;
    }
  }
  return 0;
}

}  // namespace

int runModelsBenchmark(const BenchOptions& options) {
  if (!options.models.empty()) {
    if (options.meshes.empty()) {
      std::cerr << "meshattn-bench models: needs --mesh MESH...\n";
      return 2;
    }
    torch::NoGradGuard no_grad;
    return runNamedModels(options);
  }
  if (options.meshes.empty()) {
    std::cerr << "meshattn-bench models: needs --mesh MESH...\n";
    return 2;
  }
  torch::NoGradGuard no_grad;
  for (const std::string& spec : options.meshes) {
    absl::StatusOr<geometry::SurfaceMesh> mesh = loadMeshSpec(spec);
    if (!mesh.ok()) {
      std::cerr << "meshattn-bench models: " << mesh.status().message() << "\n";
      return 1;
    }
    geometry::OperatorOptions o;
    o.eigen.k = 128;
    auto t = Clock::now();
    const geometry::OperatorSet ops = geometry::computeOperators(*mesh, o);
    const double operator_seconds = since(t);
    t = Clock::now();
    const nn::MeshTensors tensors = nn::makeMeshTensors(*mesh, ops);
    const double tensor_seconds = since(t);  // includes the Poisson factorisation
    // Inputs normalised as DiffusionNet does: centred, max radius 1.
    torch::Tensor xyz = tensors.positions - tensors.positions.mean(0);
    xyz = xyz / xyz.norm(2, 1).max();
    const torch::Tensor pose = torch::randn({75}) * 0.3;
    std::ostringstream line;
    line << "{\"mesh\":\"" << spec << "\",\"vertices\":" << mesh->numVertices() << ",\"faces\":" << mesh->numFaces()
         << ",\"threads\":" << at::get_num_threads() << ",\"operator_seconds\":" << operator_seconds
         << ",\"mesh_tensor_seconds\":" << tensor_seconds << ",\"models\":{";
    bool first = true;
    std::map<std::string, double> seconds;
    for (const Variant& v : kVariants) {
      // SA is quadratic: skipped above sa_max_vertices.
      if (std::string(v.name) == "poissonnet_sa" && mesh->numVertices() > options.sa_max_vertices) continue;
      if (!first) line << ",";
      timeVariant(v, tensors, xyz, pose, mesh->numVertices(), seconds, line);
      first = false;
    }
    line << "}}";
    std::cout << line.str() << std::endl;
  }
  return 0;
}

}  // namespace meshattn::bench
