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
#include <optional>
#include <string>

#include "tools/command_line.h"
#include "tools/progress_bar.h"
#include "worker/cache/operator_cache.h"
#include "worker/geometry/heat_kernel_signature.h"
#include "worker/geometry/mesh_io.h"
#include "worker/geometry/mesh_validation.h"
#include "worker/runtime/process_setup.h"

namespace {

using namespace meshattn;

int64_t peakResidentBytes() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return int64_t{u.ru_maxrss} * 1024;
}

struct Options {
  std::string path, cache_dir, hks_out;
  geometry::OperatorOptions operators;
  bool json = false;
  bool no_weld = false;
};

int fail(const std::string& message) {
  std::cerr << "meshattn-operators: " << message << "\n";
  return 1;
}

void printJson(const Options& opt, const geometry::ValidationReport& report, const geometry::OperatorSet& o,
               bool cached) {
  std::cout << "{\"mesh\":\"" << opt.path << "\",\"vertices\":" << report.num_vertices
            << ",\"faces\":" << report.num_faces << ",\"components\":" << report.connected_components
            << ",\"genus\":" << report.genus << ",\"boundary_loops\":" << report.boundary_loops
            << ",\"area\":" << report.total_area << ",\"from_cache\":" << (cached ? "true" : "false")
            << ",\"seconds\":" << o.timings.total() << ",\"max_residual\":" << o.eigenbasis.max_residual
            << ",\"basis_size\":" << o.eigenbasis.basis_size << ",\"estimated_peak_bytes\":"
            << geometry::estimateOperatorPeakBytes(report.num_vertices, report.num_faces, opt.operators)
            << ",\"peak_resident_bytes\":" << peakResidentBytes() << ",\"eigenvalues\":[";
  for (int i = 0; i < std::min<int>(10, o.eigenbasis.values.size()); ++i)
    std::cout << (i ? "," : "") << o.eigenbasis.values[i];
  std::cout << "]}\n";
}

void printText(const Options& opt, const geometry::ValidationReport& report, const geometry::OperatorSet& o,
               bool cached) {
  std::cout << opt.path << "\n  " << report.summary() << "\n"
            << "  operators: L " << o.L.nonZeros() << " nonzeros, G " << o.G.rows() << " x " << o.G.cols() << ", "
            << o.eigenbasis.values.size() << " eigenpairs" << (cached ? " (from the cache)" : "") << "\n"
            << "  seconds: laplacian " << o.timings.laplacian << ", mass " << o.timings.mass << ", face gradient "
            << o.timings.face_gradient << ", frames+gradients " << o.timings.frames_gradients << ", eigenpairs "
            << o.timings.eigenpairs << "\n  first eigenvalues:";
  for (int i = 0; i < std::min<int>(8, o.eigenbasis.values.size()); ++i) std::cout << ' ' << o.eigenbasis.values[i];
  std::cout << "\n";
  if (!opt.hks_out.empty()) std::cout << "  wrote heat kernel signatures to " << opt.hks_out << "\n";
}

absl::Status writeHks(const std::string& out, const geometry::SurfaceMesh& mesh, const geometry::OperatorSet& o) {
  if (out.empty() || o.eigenbasis.values.size() <= 1) return absl::OkStatus();
  const Eigen::MatrixXd hks = geometry::heatKernelSignature(o.eigenbasis, geometry::hksTimes(o.eigenbasis.values, 4));
  geometry::MeshWriteOptions w;
  for (int j = 0; j < hks.cols(); ++j) {
    w.scalar_names.push_back("hks" + std::to_string(j));
    w.scalars.push_back(hks.col(j));
  }
  return geometry::writeMesh(out, mesh, w);
}

int run(const Options& opt) {
  geometry::MeshReadOptions read;
  read.weld = !opt.no_weld;  // --no-weld: as an upload without metadata.weld, the mesh's pieces stay apart
  absl::StatusOr<geometry::LoadedMesh> loaded = geometry::readMesh(opt.path, read);
  if (!loaded.ok()) return fail(std::string(loaded.status().message()));
  const geometry::ValidationReport report = geometry::validateMesh(loaded->mesh);
  if (absl::Status s = geometry::checkForOperators(report, opt.operators.mode); !s.ok()) {
    return fail(opt.path + ": " + std::string(s.message()));
  }
  cache::OperatorCache cache({opt.cache_dir, int64_t{1} << 30});
  tools::ProgressBar bar;
  geometry::Progress progress;
  progress.report = [&](std::string_view stage, double fraction) { bar.update(stage, fraction); };
  absl::StatusOr<cache::OperatorSetPtr> ops = cache.get(loaded->mesh, opt.operators, progress);
  bar.finish();
  if (!ops.ok()) return fail(opt.path + ": " + std::string(ops.status().message()));
  const bool cached = cache.stats().disk_hits > 0;
  if (absl::Status s = writeHks(opt.hks_out, loaded->mesh, **ops); !s.ok()) return fail(std::string(s.message()));
  if (opt.json) {
    printJson(opt, report, **ops, cached);
  } else {
    printText(opt, report, **ops, cached);
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  Options o;
  bool robust = false;
  tools::CommandLine cl("meshattn-operators", "MESH [options]",
                        "Loads a mesh, validates it and computes its operators through the cache.");
  cl.option("k", &o.operators.eigen.k, "Laplacian eigenpairs");
  cl.flag("robust", &robust, "robust (intrinsic Delaunay) operators");
  cl.flag("no-weld", &o.no_weld, "keep coincident vertices apart (an upload without metadata.weld)");
  cl.option("cache", &o.cache_dir, "operator cache folder (default: memory only)");
  cl.flag("json", &o.json, "print JSON, with the residual, the memory estimate and the peak resident size");
  cl.option("hks", &o.hks_out, "write heat kernel signatures to this PLY file");
  if (std::optional<int> exit = cl.parseOrExit(argc, argv)) return *exit;
  if (cl.positional().size() != 1) {
    std::cerr << cl.usage();
    return 2;
  }
  o.path = cl.positional()[0];
  if (robust) o.operators.mode = meshattn::geometry::OperatorMode::kRobust;
  meshattn::runtime::configureProcess();
  return run(o);
}
