// The HKS dataset: closed meshes (CGAL's data meshes), each normalised to unit area and reduced to
// at most `max_vertices` by quadric decimation, with its exact heat kernel signature (k
// eigenpairs, `times` auto-scaled diffusion times, scaled form) as the target. The split is by
// mesh: a mesh's name decides its split through a hash, so a mesh is never in two splits and
// adding meshes does not move the others. With `folds`, the split is a fold of k-fold
// cross-validation instead: the usable meshes' shapes (hksShapeGroup: a mesh's variants together)
// are dealt round-robin into k folds in the order of their names' hashes; fold `fold` is the test
// split, the next fold the validation split, the others train.
#pragma once

#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "train/instance_sampling.h"
#include "worker/geometry/progress.h"
#include "worker/geometry/surface_mesh.h"

namespace meshattn::train {

struct HksDatasetOptions {
  int eigenpairs = 128;
  int times = 16;
  int min_vertices = 1000;  // smaller meshes are skipped
  int max_vertices = 5000;  // larger ones are decimated to this
  double test_fraction = 0.2, validation_fraction = 0.1;
  int folds = 0;  // k-fold cross-validation over the usable meshes (at least 3), 0: the hash split
  int fold = 0;   // the test fold, in [0, folds)
};

struct HksSample {
  std::string name;
  Split split = Split::kTrain;
  geometry::SurfaceMesh mesh;  // unit total area, centred at the origin
  Eigen::MatrixXf hks;         // #V x times
};

struct HksDataset {
  std::vector<HksSample> samples;
  std::vector<std::string> skipped;  // "name: reason" for meshes that are not closed, manifold, ...
  std::vector<const HksSample*> split(Split s) const;
};

// The split a mesh name falls in under the hash split (folds = 0).
Split hksSplitOf(const std::string& name, const HksDatasetOptions& options);
// The shape a mesh is a variant of: its lower-case name without a "refined_" prefix, up to the
// first '_' or '-' or a digit after a letter ("refined_elephant", "elephant-with-holes" ->
// "elephant"; "bunny00" -> "bunny"; "rotor_small" -> "rotor"; "3torus" -> "3torus").
std::string hksShapeGroup(const std::string& name);

// `paths`: mesh files (OBJ, PLY, OFF, STL). Meshes that are not a single closed, manifold,
// oriented surface, or too small, are listed in `skipped` with the reason.
absl::StatusOr<HksDataset> buildHksDataset(const std::vector<std::string>& paths, const HksDatasetOptions& options,
                                           const std::string& cache_directory = "",
                                           const geometry::Progress& progress = {});

}  // namespace meshattn::train
