#include "bench/operators_benchmark.h"

#include <omp.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <optional>
#include <random>
#include <sstream>

#include "bench/mesh_spec.h"
#include "bench/peak_memory.h"
#include "bench/stopwatch.h"
#include "worker/cache/operator_cache.h"
#include "worker/geometry/heat_kernel_signature.h"
#include "worker/geometry/icosphere.h"
#include "worker/geometry/operator_set.h"
#include "worker/geometry/poisson_solver.h"

namespace meshattn::bench {
namespace {

// Best-of-3 rate of C = A B with A: n x 512, B: 512 x 128 (the shape of a 128-column solve's
// output), in GFLOP/s.
double gemmGflops(int64_t n) {
  Eigen::MatrixXd A = Eigen::MatrixXd::Random(n, 512), B = Eigen::MatrixXd::Random(512, 128), C(n, 128);
  double best = 1e30;
  for (int r = 0; r < 3; ++r) {
    const auto t = Clock::now();
    C.noalias() = A * B;
    best = std::min(best, since(t));
  }
  return 2.0 * n * 512.0 * 128.0 / best / 1e9;
}

}  // namespace

int runOperatorsBenchmark(const std::vector<std::string>& args) {
  std::vector<std::string> meshes;
  int k = 128;
  int block = 0;
  bool json = false;
  for (size_t i = 0; i < args.size(); ++i) {
    if (args[i] == "--k" && i + 1 < args.size()) {
      k = std::stoi(args[++i]);
    } else if (args[i] == "--block" && i + 1 < args.size()) {
      block = std::stoi(args[++i]);
    } else if (args[i] == "--json") {
      json = true;
    } else if (!args[i].empty() && args[i][0] == '-') {
      std::cerr << "meshattn-bench operators: unknown option " << args[i] << "\n";
      return 2;
    } else {
      meshes.push_back(args[i]);
    }
  }
  if (meshes.empty()) {
    std::cerr << "usage: meshattn-bench operators MESH... [--k 128] [--block 32] [--json]\n";
    return 2;
  }
  {
    // Warm the process as a serving worker is warm: thread pool started, heap grown.
    geometry::OperatorOptions warm;
    warm.eigen.k = k;
    (void)geometry::computeOperators(geometry::icosphere(4), warm);
  }
  for (const std::string& spec : meshes) {
    absl::StatusOr<geometry::SurfaceMesh> loaded = loadMeshSpec(spec);
    if (!loaded.ok()) {
      std::cerr << "meshattn-bench operators: " << loaded.status().message() << "\n";
      return 1;
    }
    const geometry::SurfaceMesh& mesh = *loaded;
    geometry::OperatorOptions options;
    options.eigen.k = k;
    if (block > 0) options.eigen.block_size = block;
    // A serving worker computes one mesh after another, with its heap and scratch buffers warm; the
    // first computation in a process also pays first-touch page faults. total_seconds and the stages are the best of
    // three computations, first_total_seconds is the first. The first computation's allocation peak (it also grows the
    // thread's retained Krylov basis) is compared with the estimate the service reserves
    // (geometry::estimateOperatorPeakBytes).
    geometry::OperatorSet ops;
    double total = 1e30, first_total = 0, peak_mib = 0;
    for (int r = 0; r < 3; ++r) {
      const auto t_ops = Clock::now();
      std::optional<PeakMemory> memory;
      if (r == 0) memory.emplace();
      geometry::OperatorSet computed = geometry::computeOperators(mesh, options);
      const double seconds = since(t_ops);
      if (r == 0) peak_mib = memory->stopMegabytes();
      if (r == 0) first_total = seconds;
      if (seconds < total) {
        total = seconds;
        ops = std::move(computed);
      }
    }

    auto t = Clock::now();
    const Eigen::MatrixXd hks =
        geometry::heatKernelSignature(ops.eigenbasis, geometry::hksTimes(ops.eigenbasis.values, 16));
    const double hks_seconds = since(t);

    t = Clock::now();
    geometry::PoissonSolver poisson(ops.L, ops.M);
    const double factor_seconds = since(t);
    const Eigen::MatrixXd rhs = Eigen::MatrixXd::Random(mesh.numVertices(), 128);
    double solve_seconds = 1e30;
    for (int r = 0; r < 3; ++r) {
      t = Clock::now();
      const Eigen::MatrixXd u = poisson.factor().solve(rhs.topRows(poisson.factor().size()));
      solve_seconds = std::min(solve_seconds, since(t));
    }
    const double solve_gflops = poisson.factor().solveFlops(128) / solve_seconds / 1e9;
    const double gemm = gemmGflops(mesh.numVertices());

    // Cache: compute once into a fresh store, then time a memory hit and a disk hit.
    const std::string dir =
        (std::filesystem::temp_directory_path() / ("meshattn-bench-cache-" + std::to_string(::getpid()))).string();
    double hit_seconds = 0, disk_hit_seconds = 0;
    {
      cache::OperatorCache cache({dir, int64_t{4} << 30});
      (void)cache.get(mesh, options);
      t = Clock::now();
      (void)cache.get(mesh, options);
      hit_seconds = since(t);
      cache.clearMemory();
      t = Clock::now();
      (void)cache.get(mesh, options);
      disk_hit_seconds = since(t);
    }
    std::filesystem::remove_all(dir);

    const double estimated_mib =
        geometry::estimateOperatorPeakBytes(mesh.numVertices(), mesh.numFaces(), options) / double(1 << 20);
    std::ostringstream out;
    out.precision(6);
    out << "{\"mesh\":\"" << spec << "\",\"vertices\":" << mesh.numVertices() << ",\"faces\":" << mesh.numFaces()
        << ",\"k\":" << k << ",\"threads\":" << omp_get_max_threads()
        << ",\"seconds\":{\"laplacian\":" << ops.timings.laplacian << ",\"mass\":" << ops.timings.mass
        << ",\"face_gradient\":" << ops.timings.face_gradient
        << ",\"frames_gradients\":" << ops.timings.frames_gradients << ",\"factorization\":" << factor_seconds
        << ",\"eigenpairs\":" << ops.timings.eigenpairs << ",\"hks\":" << hks_seconds
        << ",\"solve_128\":" << solve_seconds << "},\"total_seconds\":" << total
        << ",\"first_total_seconds\":" << first_total << ",\"cache_hit_seconds\":" << hit_seconds
        << ",\"cache_disk_hit_seconds\":" << disk_hit_seconds << ",\"cache_hit_fraction\":" << hit_seconds / total
        << ",\"factor_nonzeros\":" << poisson.factor().factorNonzeros() << ",\"solve_gflops\":" << solve_gflops
        << ",\"gemm_gflops\":" << gemm << ",\"solve_vs_gemm\":" << solve_gflops / gemm
        << ",\"eigen_basis_size\":" << ops.eigenbasis.basis_size
        << ",\"eigen_max_residual\":" << ops.eigenbasis.max_residual << ",\"peak_allocated_mib\":" << peak_mib
        << ",\"estimated_peak_mib\":" << estimated_mib
        << ",\"estimate_over_peak\":" << estimated_mib / std::max(peak_mib, 1e-9) << ",\"eigenvalues\":[";
    for (int i = 0; i < std::min<int>(10, ops.eigenbasis.values.size()); ++i)
      out << (i ? "," : "") << ops.eigenbasis.values[i];
    out << "]}";
    if (json) {
      std::cout << out.str() << std::endl;
    } else {
      std::cout << spec << ": " << mesh.numVertices() << " vertices, total " << total << " s (first run " << first_total
                << " s; eigenpairs " << ops.timings.eigenpairs << " s), solve " << solve_gflops << " GFLOP/s vs GEMM "
                << gemm << " GFLOP/s\n"
                << out.str() << "\n";
    }
  }
  return 0;
}

}  // namespace meshattn::bench
