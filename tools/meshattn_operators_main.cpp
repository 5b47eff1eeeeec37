// meshattn-operators: load a mesh, validate it, compute its operators through the cache and print
// a summary (text or --json). The operator pipeline of the service, run locally.
//
//   meshattn-operators MESH [--k 128] [--robust] [--no-weld] [--cache DIR] [--json] [--hks OUT.ply]
//
// --json adds the eigensolver's largest relative residual and basis size, the estimated peak
// memory (geometry::estimateOperatorPeakBytes, what the service reserves) and the measured peak
// resident size of the process, so the estimate can be checked against the measurement.

#include <sys/resource.h>

#include <iostream>
#include <string>

#include "tools/progress_bar.h"
#include "worker/cache/operator_cache.h"
#include "worker/geometry/heat_kernel_signature.h"
#include "worker/geometry/mesh_io.h"
#include "worker/geometry/mesh_validation.h"
#include "worker/runtime/process_setup.h"

namespace {

int64_t peakResidentBytes() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return int64_t{u.ru_maxrss} * 1024;
}

int usage() {
  std::cerr
      << "usage: meshattn-operators MESH [--k 128] [--robust] [--no-weld] [--cache DIR] [--json] [--hks OUT.ply]\n";
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  using namespace meshattn;
  std::string path, cache_dir, hks_out;
  geometry::OperatorOptions options;
  bool json = false;
  bool weld = true;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--k" && i + 1 < argc) {
      options.eigen.k = std::stoi(argv[++i]);
    } else if (a == "--no-weld") {
      weld = false;  // as an upload without metadata.weld: the mesh's pieces stay apart
    } else if (a == "--robust") {
      options.mode = geometry::OperatorMode::kRobust;
    } else if (a == "--cache" && i + 1 < argc) {
      cache_dir = argv[++i];
    } else if (a == "--hks" && i + 1 < argc) {
      hks_out = argv[++i];
    } else if (a == "--json") {
      json = true;
    } else if (!a.empty() && a[0] == '-') {
      return usage();
    } else {
      path = a;
    }
  }
  if (path.empty()) return usage();
  runtime::configureProcess();

  geometry::MeshReadOptions read;
  read.weld = weld;
  absl::StatusOr<geometry::LoadedMesh> loaded = geometry::readMesh(path, read);
  if (!loaded.ok()) {
    std::cerr << "meshattn-operators: " << loaded.status().message() << "\n";
    return 1;
  }
  const geometry::ValidationReport report = geometry::validateMesh(loaded->mesh);
  if (absl::Status s = geometry::checkForOperators(report, options.mode); !s.ok()) {
    std::cerr << "meshattn-operators: " << path << ": " << s.message() << "\n";
    return 1;
  }
  cache::OperatorCache cache({cache_dir, int64_t{1} << 30});
  tools::ProgressBar bar;
  geometry::Progress progress;
  progress.report = [&](std::string_view stage, double fraction) { bar.update(stage, fraction); };
  absl::StatusOr<cache::OperatorSetPtr> ops = cache.get(loaded->mesh, options, progress);
  bar.finish();
  if (!ops.ok()) {
    std::cerr << "meshattn-operators: " << path << ": " << ops.status().message() << "\n";
    return 1;
  }
  const geometry::OperatorSet& o = **ops;
  const bool cached = cache.stats().disk_hits > 0;
  if (!hks_out.empty() && o.eigenbasis.values.size() > 1) {
    const Eigen::MatrixXd hks = geometry::heatKernelSignature(o.eigenbasis, geometry::hksTimes(o.eigenbasis.values, 4));
    geometry::MeshWriteOptions w;
    for (int j = 0; j < hks.cols(); ++j) {
      w.scalar_names.push_back("hks" + std::to_string(j));
      w.scalars.push_back(hks.col(j));
    }
    if (absl::Status s = geometry::writeMesh(hks_out, loaded->mesh, w); !s.ok()) {
      std::cerr << "meshattn-operators: " << s.message() << "\n";
      return 1;
    }
  }
  if (json) {
    std::cout << "{\"mesh\":\"" << path << "\",\"vertices\":" << report.num_vertices
              << ",\"faces\":" << report.num_faces << ",\"components\":" << report.connected_components
              << ",\"genus\":" << report.genus << ",\"boundary_loops\":" << report.boundary_loops
              << ",\"area\":" << report.total_area << ",\"from_cache\":" << (cached ? "true" : "false")
              << ",\"seconds\":" << o.timings.total() << ",\"max_residual\":" << o.eigenbasis.max_residual
              << ",\"basis_size\":" << o.eigenbasis.basis_size << ",\"estimated_peak_bytes\":"
              << geometry::estimateOperatorPeakBytes(report.num_vertices, report.num_faces, options)
              << ",\"peak_resident_bytes\":" << peakResidentBytes() << ",\"eigenvalues\":[";
    for (int i = 0; i < std::min<int>(10, o.eigenbasis.values.size()); ++i)
      std::cout << (i ? "," : "") << o.eigenbasis.values[i];
    std::cout << "]}\n";
    return 0;
  }
  std::cout << path << "\n  " << report.summary() << "\n"
            << "  operators: L " << o.L.nonZeros() << " nonzeros, G " << o.G.rows() << " x " << o.G.cols() << ", "
            << o.eigenbasis.values.size() << " eigenpairs" << (cached ? " (from the cache)" : "") << "\n"
            << "  seconds: laplacian " << o.timings.laplacian << ", mass " << o.timings.mass << ", face gradient "
            << o.timings.face_gradient << ", frames+gradients " << o.timings.frames_gradients << ", eigenpairs "
            << o.timings.eigenpairs << "\n  first eigenvalues:";
  for (int i = 0; i < std::min<int>(8, o.eigenbasis.values.size()); ++i) std::cout << ' ' << o.eigenbasis.values[i];
  std::cout << "\n";
  if (!hks_out.empty()) std::cout << "  wrote heat kernel signatures to " << hks_out << "\n";
  return 0;
}
