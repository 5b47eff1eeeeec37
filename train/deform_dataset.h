// The deformation dataset: (source mesh, target pose vector, target vertex positions) pairs of a
// skinned character, for pose-conditioned deformation (the NJF head with cross-attention).
//
// Single source: every pair starts from the rest pose of its shape variation. Arbitrary source:
// the source is itself a random pose. Pairs are drawn as instance_sampling.h says, so the splits
// never share a pose or a shape; deterministic, cached on disk. `finger_vertices` marks
// the vertices the loss weights extra (those whose dominant joint is a finger or thumb joint).
#pragma once

#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "train/instance_sampling.h"
#include "worker/geometry/progress.h"

namespace meshattn::train {

struct DeformDatasetOptions {
  InstanceSampling sampling;  // one instance per pair: its shape and target pose
  bool arbitrary_source = false;
};

struct DeformSample {
  int index = 0;
  Split split = Split::kTrain;
  geometry::SurfaceMesh source;  // V: #V x 3 (posed by source_pose), F: the template's
  Pose source_pose;              // zero for single-source pairs
  Pose target_pose;              // the conditioning: #J x 3 axis-angle
  geometry::Vertices target;     // #V x 3
};

struct DeformDataset {
  std::vector<DeformSample> samples;
  std::vector<char> finger_vertices;  // #V
  std::vector<const DeformSample*> split(Split s) const;
};

// Vertices whose largest weight is on a joint whose name contains "finger" or "thumb" (any case).
std::vector<char> fingerVertices(const SkinnedCharacter& c);

absl::StatusOr<DeformDataset> buildDeformDataset(const SkinnedCharacter& character, const DeformDatasetOptions& options,
                                                 const std::string& cache_directory = "",
                                                 const geometry::Progress& progress = {});

}  // namespace meshattn::train
