#include "bench/models_benchmark.h"

#include <torch/torch.h>

#include <chrono>
#include <fstream>
#include <iostream>
#include <memory>
#include <sstream>

#include "bench/diffusionnet_reference.h"
#include "bench/mesh_spec.h"
#include "bench/peak_memory.h"
#include "bench/stopwatch.h"
#include "worker/geometry/operator_set.h"
#include "worker/nn/mesh_tensors.h"
#include "worker/nn/model.h"

namespace meshattn::bench {
namespace {

struct Variant {
  const char* name;
  const char* config;
};

// The backbone configuration of the targets: 4 blocks x 128, xyz in, 64 out.
const Variant kVariants[] = {
    {"poissonnet", R"({"blocks": 4, "width": 128, "out_channels": 64})"},
    {"poissonnet_ca",
     R"({"blocks": 4, "width": 128, "out_channels": 64, "cross_attention_blocks": [0, 1, 2, 3], "pose_joints": 25})"},
    {"poissonnet_sa", R"({"blocks": 4, "width": 128, "out_channels": 64, "self_attention_blocks": [3]})"},
    {"diffusionnet", R"({"backbone": "diffusionnet", "blocks": 4, "width": 128, "out_channels": 64})"},
};

// One variant's timings on a mesh: best of `repeats` forwards, peak memory above the inputs, and for
// DiffusionNet its reference formulation interleaved (so both see the same machine) with the
// outputs' largest relative difference. Appends "name":{...} to `line`; PoissonNet's time becomes
// `backbone`, the reference of the variants after it.
void timeVariant(const Variant& v, const nn::MeshTensors& tensors, const torch::Tensor& xyz, const torch::Tensor& pose,
                 int64_t vertices, double& backbone, std::ostringstream& line) {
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
  const int repeats = vertices > 50000 ? 1 : diffusionnet ? 10 : 3;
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
  if (std::string(v.name) == "poissonnet") backbone = best;
  line << "\"" << v.name << "\":{\"seconds\":" << best << ",\"peak_mb_above_inputs\":" << peak;
  if (backbone > 0) line << ",\"vs_poissonnet\":" << best / backbone;
  if (reference) {
    line << ",\"reference_seconds\":" << reference_best << ",\"speedup_vs_reference\":" << reference_best / best
         << ",\"max_relative_difference\":" << difference;
  }
  line << "}";
}

}  // namespace

int runModelsBenchmark(const BenchOptions& options) {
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
    double backbone = 0;
    for (const Variant& v : kVariants) {
      // SA is quadratic: skipped above sa_max_vertices.
      if (std::string(v.name) == "poissonnet_sa" && mesh->numVertices() > options.sa_max_vertices) continue;
      if (!first) line << ",";
      timeVariant(v, tensors, xyz, pose, mesh->numVertices(), backbone, line);
      first = false;
    }
    line << "}}";
    std::cout << line.str() << std::endl;
  }
  return 0;
}

}  // namespace meshattn::bench
