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
#include "worker/geometry/eigenbasis.h"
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

// One mesh's figures.
struct OperatorsCase {
  geometry::OperatorSet ops;  // of the fastest of three computations
  double total = 1e30, first_total = 0, peak_mib = 0, estimated_mib = 0;
  double hks_seconds = 0, factor_seconds = 0, solve_seconds = 1e30, solve_gflops = 0, gemm_gflops = 0;
  int64_t factor_nonzeros = 0;
  double hit_seconds = 0, disk_hit_seconds = 0;
  double no_eigenpairs_seconds = 1e30;  // the set without eigenpairs
  double intrinsic_seconds = 1e30;      // the intrinsic tier alone (what a PoissonNet model on xyz computes)
  // The eigensolve alone with the default partial reorthogonalisation, with the semi-orthogonal
  // basis (every block projected) and with full reorthogonalisation (the reference), best of three
  // each, interleaved; the largest relative difference of the eigenvalues from the reference's and
  // each one's M-orthonormality error.
  double eigen_seconds = 1e30, eigen_semi_seconds = 1e30, eigen_full_seconds = 1e30;
  double eigen_difference = 0, eigen_semi_difference = 0;
  double eigen_orthonormality = 0, eigen_semi_orthonormality = 0, eigen_full_orthonormality = 0;
  int eigen_partial_skips = 0, eigen_semi_skips = 0;
};

// A serving worker computes one mesh after another, with its heap and scratch buffers warm; the
// first computation in a process also pays first-touch page faults. total and the stages are the
// best of three computations, first_total is the first. The first computation's allocation peak
// (it also grows the thread's retained Krylov basis) is compared with the estimate the service
// reserves (geometry::estimateOperatorPeakBytes). The set without eigenpairs and the intrinsic
// tier alone (what a PoissonNet model on xyz input computes) are timed alike.
void measureOperators(const geometry::SurfaceMesh& mesh, const geometry::OperatorOptions& options, OperatorsCase& c) {
  for (int r = 0; r < 3; ++r) {
    const auto t_ops = Clock::now();
    std::optional<PeakMemory> memory;
    if (r == 0) memory.emplace();
    geometry::OperatorSet computed = geometry::computeOperators(mesh, options);
    const double seconds = since(t_ops);
    if (r == 0) c.peak_mib = memory->stopMegabytes();
    if (r == 0) c.first_total = seconds;
    if (seconds < c.total) {
      c.total = seconds;
      c.ops = std::move(computed);
    }
  }
  c.estimated_mib = geometry::estimateOperatorPeakBytes(mesh.numVertices(), mesh.numFaces(), options) / double(1 << 20);
  geometry::OperatorOptions none = options;
  none.eigen.k = 0;
  geometry::OperatorOptions intrinsic = none;
  intrinsic.vertex_operators = false;
  for (int r = 0; r < 3; ++r) {
    auto t = Clock::now();
    (void)geometry::computeOperators(mesh, none);
    c.no_eigenpairs_seconds = std::min(c.no_eigenpairs_seconds, since(t));
    t = Clock::now();
    (void)geometry::computeOperators(mesh, intrinsic);
    c.intrinsic_seconds = std::min(c.intrinsic_seconds, since(t));
  }
}

double orthonormalityError(const geometry::Eigenbasis& e, const Eigen::VectorXd& M) {
  const Eigen::MatrixXd gram = e.vectors.transpose() * M.asDiagonal() * e.vectors;
  return (gram - Eigen::MatrixXd::Identity(gram.rows(), gram.cols())).cwiseAbs().maxCoeff();
}

double largestRelativeDifference(const Eigen::VectorXd& a, const Eigen::VectorXd& reference) {
  return ((a - reference).array().abs() / reference.array().abs().max(1e-12 * reference.maxCoeff())).maxCoeff();
}

void measureReorthogonalization(const geometry::OperatorOptions& options, OperatorsCase& c) {
  if (options.eigen.k <= 0) return;
  geometry::EigenbasisOptions partial = options.eigen, semi = options.eigen, full = options.eigen;
  partial.reorthogonalization = geometry::Reorthogonalization::kPartial;
  semi.reorthogonalization = geometry::Reorthogonalization::kSemi;
  full.reorthogonalization = geometry::Reorthogonalization::kFull;
  geometry::Eigenbasis a, b, reference;
  auto time = [&](const geometry::EigenbasisOptions& o, geometry::Eigenbasis& e, double& best) {
    const auto t = Clock::now();
    e = geometry::computeEigenbasis(c.ops.L, c.ops.M, o);
    best = std::min(best, since(t));
  };
  for (int r = 0; r < 3; ++r) {
    time(partial, a, c.eigen_seconds);
    time(semi, b, c.eigen_semi_seconds);
    time(full, reference, c.eigen_full_seconds);
  }
  c.eigen_difference = largestRelativeDifference(a.values, reference.values);
  c.eigen_semi_difference = largestRelativeDifference(b.values, reference.values);
  c.eigen_orthonormality = orthonormalityError(a, c.ops.M);
  c.eigen_semi_orthonormality = orthonormalityError(b, c.ops.M);
  c.eigen_full_orthonormality = orthonormalityError(reference, c.ops.M);
  c.eigen_partial_skips = a.skipped_subtractions;
  c.eigen_semi_skips = b.skipped_subtractions;
}

// HKS, the Poisson factorization and a 128-column solve beside a dense GEMM of the same output.
void measureSolves(const geometry::SurfaceMesh& mesh, OperatorsCase& c) {
  auto t = Clock::now();
  const Eigen::MatrixXd hks =
      geometry::heatKernelSignature(c.ops.eigenbasis, geometry::hksTimes(c.ops.eigenbasis.values, 16));
  c.hks_seconds = since(t);
  t = Clock::now();
  geometry::PoissonSolver poisson(c.ops.L, c.ops.M);
  c.factor_seconds = since(t);
  const Eigen::MatrixXd rhs = Eigen::MatrixXd::Random(mesh.numVertices(), 128);
  for (int r = 0; r < 3; ++r) {
    t = Clock::now();
    const Eigen::MatrixXd u = poisson.factor().solve(rhs.topRows(poisson.factor().size()));
    c.solve_seconds = std::min(c.solve_seconds, since(t));
  }
  c.solve_gflops = poisson.factor().solveFlops(128) / c.solve_seconds / 1e9;
  c.factor_nonzeros = poisson.factor().factorNonzeros();
  c.gemm_gflops = gemmGflops(mesh.numVertices());
}

// Computes once into a fresh store, then times a memory hit and a disk hit.
void measureCache(const geometry::SurfaceMesh& mesh, const geometry::OperatorOptions& options, OperatorsCase& c) {
  const std::string dir =
      (std::filesystem::temp_directory_path() / ("meshattn-bench-cache-" + std::to_string(::getpid()))).string();
  {
    cache::OperatorCache cache({dir, int64_t{4} << 30});
    (void)cache.get(mesh, options);
    auto t = Clock::now();
    (void)cache.get(mesh, options);
    c.hit_seconds = since(t);
    cache.clearMemory();
    t = Clock::now();
    (void)cache.get(mesh, options);
    c.disk_hit_seconds = since(t);
  }
  std::filesystem::remove_all(dir);
}

std::string caseJson(const std::string& spec, const geometry::SurfaceMesh& mesh, int k, const OperatorsCase& c) {
  const geometry::OperatorSet& ops = c.ops;
  std::ostringstream out;
  out.precision(6);
  out << "{\"mesh\":\"" << spec << "\",\"vertices\":" << mesh.numVertices() << ",\"faces\":" << mesh.numFaces()
      << ",\"k\":" << k << ",\"threads\":" << omp_get_max_threads()
      << ",\"seconds\":{\"laplacian\":" << ops.timings.laplacian << ",\"mass\":" << ops.timings.mass
      << ",\"face_gradient\":" << ops.timings.face_gradient << ",\"frames_gradients\":" << ops.timings.frames_gradients
      << ",\"factorization\":" << c.factor_seconds << ",\"eigenpairs\":" << ops.timings.eigenpairs
      << ",\"hks\":" << c.hks_seconds << ",\"solve_128\":" << c.solve_seconds << "},\"total_seconds\":" << c.total
      << ",\"first_total_seconds\":" << c.first_total << ",\"no_eigenpairs_seconds\":" << c.no_eigenpairs_seconds
      << ",\"no_eigenpairs_over_total\":" << c.no_eigenpairs_seconds / c.total
      << ",\"intrinsic_seconds\":" << c.intrinsic_seconds
      << ",\"intrinsic_over_total\":" << c.intrinsic_seconds / c.total << ",\"cache_hit_seconds\":" << c.hit_seconds
      << ",\"cache_disk_hit_seconds\":" << c.disk_hit_seconds << ",\"cache_hit_fraction\":" << c.hit_seconds / c.total
      << ",\"factor_nonzeros\":" << c.factor_nonzeros << ",\"solve_gflops\":" << c.solve_gflops
      << ",\"gemm_gflops\":" << c.gemm_gflops << ",\"solve_vs_gemm\":" << c.solve_gflops / c.gemm_gflops
      << ",\"eigen_basis_size\":" << ops.eigenbasis.basis_size
      << ",\"eigen_skipped_subtractions\":" << ops.eigenbasis.skipped_subtractions
      << ",\"eigenpairs_seconds\":" << c.eigen_seconds << ",\"eigenpairs_semi_seconds\":" << c.eigen_semi_seconds
      << ",\"eigenpairs_full_reorthogonalization_seconds\":" << c.eigen_full_seconds
      << ",\"full_over_partial\":" << c.eigen_full_seconds / c.eigen_seconds
      << ",\"semi_over_partial\":" << c.eigen_semi_seconds / c.eigen_seconds
      << ",\"partial_skipped_blocks\":" << c.eigen_partial_skips << ",\"semi_skipped_blocks\":" << c.eigen_semi_skips
      << ",\"eigenvalues_max_relative_difference\":" << c.eigen_difference
      << ",\"semi_eigenvalues_max_relative_difference\":" << c.eigen_semi_difference
      << ",\"orthonormality_error\":" << c.eigen_orthonormality
      << ",\"semi_orthonormality_error\":" << c.eigen_semi_orthonormality
      << ",\"full_orthonormality_error\":" << c.eigen_full_orthonormality
      << ",\"eigen_max_residual\":" << ops.eigenbasis.max_residual << ",\"peak_allocated_mib\":" << c.peak_mib
      << ",\"estimated_peak_mib\":" << c.estimated_mib
      << ",\"estimate_over_peak\":" << c.estimated_mib / std::max(c.peak_mib, 1e-9) << ",\"eigenvalues\":[";
  for (int i = 0; i < std::min<int>(10, ops.eigenbasis.values.size()); ++i)
    out << (i ? "," : "") << ops.eigenbasis.values[i];
  out << "]}";
  return out.str();
}

}  // namespace

int runOperatorsBenchmark(const BenchOptions& options) {
  if (options.meshes.empty()) {
    std::cerr << "meshattn-bench operators: no mesh given\n";
    return 2;
  }
  {
    // Warm the process as a serving worker is warm: thread pool started, heap grown.
    geometry::OperatorOptions warm;
    warm.eigen.k = options.k;
    (void)geometry::computeOperators(geometry::icosphere(4), warm);
  }
  for (const std::string& spec : options.meshes) {
    absl::StatusOr<geometry::SurfaceMesh> mesh = loadMeshSpec(spec);
    if (!mesh.ok()) {
      std::cerr << "meshattn-bench operators: " << mesh.status().message() << "\n";
      return 1;
    }
    geometry::OperatorOptions o;
    o.eigen.k = options.k;
    if (options.block > 0) o.eigen.block_size = options.block;
    OperatorsCase c;
    measureOperators(*mesh, o, c);
    measureReorthogonalization(o, c);
    measureSolves(*mesh, c);
    measureCache(*mesh, o, c);
    const std::string line = caseJson(spec, *mesh, options.k, c);
    if (options.json) {
      std::cout << line << std::endl;
    } else {
      std::cout << spec << ": " << mesh->numVertices() << " vertices, total " << c.total << " s (first run "
                << c.first_total << " s; eigenpairs " << c.ops.timings.eigenpairs << " s), solve " << c.solve_gflops
                << " GFLOP/s vs GEMM " << c.gemm_gflops << " GFLOP/s\n"
                << line << "\n";
    }
  }
  return 0;
}

}  // namespace meshattn::bench
