// The canonical-signals dataset: the first `signals` M-orthonormal Laplacian eigenfunctions of a
// character's rest-pose template, carried by correspondence to posed, shape-varied and
// re-triangulated instances (the paper's high-frequency intrinsic-signal task).
//
// Instances are drawn as instance_sampling.h says, so the splits never share a pose or a shape. Posed instances keep
// the template's connectivity and so its signals exactly; re-triangulated instances interpolate them at their vertices'
// ground-truth source points. Deterministic, and cached on disk under a key that hashes the template and the options.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "train/instance_sampling.h"
#include "worker/geometry/progress.h"

namespace meshattn::train {

// kIsotropicRemesh is the independent re-meshing (retriangulation.h's isotropicRemesh): its
// vertices are not the template's, and its ground truth comes from the closest surface point.
enum class Remeshing { kOriginal, kCoarsened, kSubdivided, kVariableDensity, kRandomRemesh, kIsotropicRemesh };
const char* toString(Remeshing kind);

struct SignalsDatasetOptions {
  int signals = 64;  // eigenfunctions of the template
  InstanceSampling sampling;
  // Re-triangulations: training instances cycle through `train_remeshing`, validation instances
  // through `validation_remeshing` (empty: the test kinds) and test instances through
  // `test_remeshing` (the robustness table needs every kind on held-out poses).
  std::vector<Remeshing> train_remeshing = {Remeshing::kOriginal, Remeshing::kRandomRemesh};
  std::vector<Remeshing> validation_remeshing = {};
  std::vector<Remeshing> test_remeshing = {Remeshing::kOriginal, Remeshing::kCoarsened, Remeshing::kSubdivided,
                                           Remeshing::kVariableDensity};
  // Every test instance in every test kind (one sample each, sharing the instance's index), so
  // that kinds are compared on the same poses and shapes; false: each in one kind, cycled.
  bool test_every_remeshing = false;
  // Where the template's targets are kept (signal_targets.h); empty: computed every time, so
  // they depend on the eigensolver.
  std::string targets_folder;
  // Lanczos block width of a first computation of the targets (16 gave the committed ones).
  int eigen_block_size = 16;
};

struct SignalSample {
  int index = 0;  // the instance (its pose and shape); its re-triangulations share it
  Split split = Split::kTrain;
  Remeshing remeshing = Remeshing::kOriginal;
  geometry::SurfaceMesh mesh;  // V: #V x 3, F: #F x 3
  Eigen::MatrixXf signals;     // #V x signals
  Pose pose;                   // #J x 3
};

struct SignalsDataset {
  Eigen::MatrixXd template_signals;  // #V_template x signals, M-orthonormal on the rest mesh
  std::string targets_sha256;        // of the targets file ("" without a targets folder)
  std::vector<SignalSample> samples;
  std::vector<const SignalSample*> split(Split s) const;
};

// `cache_directory` empty: no cache. `progress` is told each instance built.
absl::StatusOr<SignalsDataset> buildSignalsDataset(const SkinnedCharacter& character,
                                                   const SignalsDatasetOptions& options,
                                                   const std::string& cache_directory = "",
                                                   const geometry::Progress& progress = {});

}  // namespace meshattn::train
