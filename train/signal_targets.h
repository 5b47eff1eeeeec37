// Signal targets: the canonical-signal task's targets, a template's first k M-orthonormal
// Laplacian eigenfunctions, held as data rather than as a solver's output.
//
// An eigenfunction is defined up to its sign, and within a cluster of (nearly) equal eigenvalues
// up to a rotation of the cluster's basis; which one an eigensolver returns depends on its Krylov
// space (block size, start vectors, the order of its floating-point sums). So the targets are
// computed once and kept as a checksummed file per template and k, in a targets folder (the data
// folder's `targets/`, committed with the repository for the bundled characters); every dataset
// built for that template reads them back, whatever the solver does. The file names the
// template's content digest, so targets never attach to another mesh, and its SHA-256 is what a
// model card records.
//
// File (worker/cache/checksummed_file.h, magic "MASIGTG1"): template digest (32) | k i32 |
// the #V x k double matrix (dataset_file.h layout).
#pragma once

#include <Eigen/Core>
#include <string>

#include "absl/status/statusor.h"
#include "worker/geometry/surface_mesh.h"

namespace meshattn::train {

struct SignalTargets {
  Eigen::MatrixXd vectors;  // #V x k, M-orthonormal on the template
  std::string sha256;       // hex SHA-256 of the file's bytes
  bool computed = false;    // the file was absent: computed and written by this call
};

// folder/<first 16 hex digits of the template's digest>-k<k>.targets
std::string signalTargetsPath(const std::string& folder, const geometry::SurfaceMesh& rest, int k);

// The targets of `rest`: read from the folder's file or, when there is none, computed with Lanczos
// blocks of `block_size` and written there (an empty folder: computed, not written, no digest).
// DATA_LOSS for a damaged file; INVALID_ARGUMENT for a file of another mesh or another k.
absl::StatusOr<SignalTargets> signalTargets(const std::string& folder, const geometry::SurfaceMesh& rest, int k,
                                            int block_size = 16);

}  // namespace meshattn::train
