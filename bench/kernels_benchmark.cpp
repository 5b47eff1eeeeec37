#include "bench/kernels_benchmark.h"

#include <omp.h>
#include <torch/torch.h>

#include <Eigen/Core>
#include <algorithm>
#include <functional>
#include <iostream>
#include <sstream>
#include <string>

#include "bench/mesh_spec.h"
#include "bench/stopwatch.h"
#include "worker/geometry/kernel_path.h"
#include "worker/geometry/operator_set.h"
#include "worker/geometry/sparse_cholesky.h"
#include "worker/nn/mesh_tensors.h"
#include "worker/nn/model.h"

namespace meshattn::bench {
namespace {

using geometry::KernelPath;

// Best of `repeats` runs of `fn` under `path`.
double best(KernelPath path, int repeats, const std::function<void()>& fn) {
  const geometry::ScopedKernelPath scoped(path);
  double seconds = 1e30;
  for (int r = 0; r < repeats; ++r) {
    const auto t = Clock::now();
    fn();
    seconds = std::min(seconds, since(t));
  }
  return seconds;
}

double relativeDifference(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) {
  return (a - b).cwiseAbs().maxCoeff() / std::max(b.cwiseAbs().maxCoeff(), 1e-300);
}

double relativeDifference(const torch::Tensor& a, const torch::Tensor& b) {
  return (a - b).abs().max().item<double>() / std::max(b.abs().max().item<double>(), 1e-30);
}

// "name":{"fast_seconds":..,"reference_seconds":..,"reference_over_fast":..,"max_relative_difference":..}
void pair(std::ostringstream& line, const char* name, double fast, double reference, double difference) {
  line << ",\"" << name << "\":{\"fast_seconds\":" << fast << ",\"reference_seconds\":" << reference
       << ",\"reference_over_fast\":" << reference / fast << ",\"max_relative_difference\":" << difference << "}";
}

void timeModel(std::ostringstream& line, const char* name, const std::string& config, const nn::MeshTensors& tensors,
               int repeats) {
  torch::manual_seed(0);
  nn::MeshModel model(*nn::parseModelConfig(config));
  model->eval();
  torch::NoGradGuard no_grad;
  const std::vector<nn::ModelInput> batch = {{&tensors, tensors.positions, {}}};
  torch::Tensor fast_out, reference_out;
  const auto run = [&](torch::Tensor& out) { out = model->forward(batch)[0].values; };
  run(fast_out);  // warm-up
  const double fast = best(KernelPath::kFast, repeats, [&] { run(fast_out); });
  const double reference = best(KernelPath::kReference, repeats, [&] { run(reference_out); });
  pair(line, name, fast, reference, relativeDifference(fast_out, reference_out));
}

}  // namespace

int runKernelsBenchmark(const BenchOptions& options) {
  if (options.meshes.empty()) {
    std::cerr << "meshattn-bench kernels: no mesh given\n";
    return 2;
  }
  const int machine = omp_get_max_threads();
  for (const std::string& spec : options.meshes) {
    absl::StatusOr<geometry::SurfaceMesh> mesh = loadMeshSpec(spec);
    if (!mesh.ok()) {
      std::cerr << "meshattn-bench kernels: " << mesh.status().message() << "\n";
      return 1;
    }
    const int64_t n = mesh->numVertices();
    geometry::OperatorOptions o;
    o.eigen.k = options.k;
    const geometry::OperatorSet base = geometry::computeOperators(*mesh, o);  // warm-up, and the model inputs
    const nn::MeshTensors tensors = nn::makeMeshTensors(*mesh, base);
    geometry::SparseMatrix A = base.L;
    A.diagonal() += base.M;
    const geometry::SparseCholesky factor(A);
    const Eigen::MatrixXd B = Eigen::MatrixXd::Random(n, 8);
    const int repeats = n > 50000 ? 1 : 3;
    for (int threads = 1; threads <= machine; ++threads) {
      omp_set_num_threads(threads);
      std::ostringstream line;
      line.precision(6);
      line << "{\"mesh\":\"" << spec << "\",\"vertices\":" << n << ",\"threads\":" << threads << ",\"k\":" << options.k;
      geometry::OperatorSet fast_ops, reference_ops;
      const double fast = best(KernelPath::kFast, repeats, [&] { fast_ops = geometry::computeOperators(*mesh, o); });
      const double reference =
          best(KernelPath::kReference, repeats, [&] { reference_ops = geometry::computeOperators(*mesh, o); });
      pair(line, "operators", fast, reference,
           relativeDifference(fast_ops.eigenbasis.values, reference_ops.eigenbasis.values));
      Eigen::MatrixXd fast_x, reference_x;
      const double solve_fast = best(KernelPath::kFast, 20, [&] { fast_x = factor.solve(B); });
      const double solve_reference = best(KernelPath::kReference, 20, [&] { reference_x = factor.solve(B); });
      pair(line, "solve_8", solve_fast, solve_reference, relativeDifference(fast_x, reference_x));
      if (n <= options.sa_max_vertices) {
        timeModel(line, "poissonnet_sa",
                  R"({"blocks": 4, "width": 128, "out_channels": 64, "self_attention_blocks": [3],
                      "attention_heads": 4})",
                  tensors, repeats);
      }
      timeModel(line, "diffusionnet", R"({"backbone": "diffusionnet", "blocks": 4, "width": 128, "out_channels": 64})",
                tensors, repeats);
      line << "}";
      std::cout << line.str() << std::endl;
    }
    omp_set_num_threads(machine);
  }
  return 0;
}

}  // namespace meshattn::bench
