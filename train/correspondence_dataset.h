// The correspondence dataset: pairs (A, B) of posed, shape-varied, re-triangulated instances of a
// skinned character, B optionally partial, with the ground-truth map and what geodesic errors need.
//
// Every vertex of A and of B carries the template surface point it lies on (a face of the rest
// mesh and barycentric coordinates). A map goes from B (the query, maybe partial) to A (the full
// reference): the true match of a vertex of B is a point of A's surface, and the error of a
// predicted match is the geodesic distance on A's full surface (the posed, shape-varied template
// before re-triangulation), normalised by the square root of that surface's area. Pair i draws A's and B's instances
// from its own stream (instance_sampling.h), so the splits never share a pose or a shape; `partial` only removes
// faces from B, so the full and the partial datasets built from one seed hold the same instances.
#pragma once

#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "train/instance_sampling.h"
#include "train/retriangulation.h"
#include "worker/geometry/progress.h"

namespace meshattn::train {

// How B is made partial.
enum class PartialCut {
  kNone,         // B is whole
  kRandomFaces,  // a uniform random sample of the faces removed (the paper's protocol): many small holes
  kPatches,      // random geodesic-ball patches removed: whole regions (a fingertip, a side) missing
};
const char* toString(PartialCut cut);

struct CorrespondenceDatasetOptions {
  InstanceSampling sampling;  // one pair per instance index
  PartialCut partial = PartialCut::kNone;
  double max_removed = 0.3;  // removed fraction of B's faces, uniform in [0, max_removed]
};

struct CorrespondencePair {
  int index = 0;
  Split split = Split::kTrain;
  geometry::SurfaceMesh a, b;                    // re-triangulated (B maybe partial)
  std::vector<SurfacePoint> a_points, b_points;  // per vertex: the template surface point
  geometry::Vertices a_surface;                  // A's full surface: #V_template x 3 (template faces)
  double removed_fraction = 0;                   // of B's faces (0 when not partial)
};

struct CorrespondenceDataset {
  geometry::Faces template_faces;  // #F_template x 3
  std::vector<CorrespondencePair> pairs;
  std::vector<const CorrespondencePair*> split(Split s) const;
};

absl::StatusOr<CorrespondenceDataset> buildCorrespondenceDataset(const SkinnedCharacter& character,
                                                                 const CorrespondenceDatasetOptions& options,
                                                                 const std::string& cache_directory = "",
                                                                 const geometry::Progress& progress = {});

// Geodesic error of a map from B to A: for every vertex i of B, the distance on A's full surface
// between B's true point and the template point of its predicted match `match[i]` (a vertex of A),
// divided by sqrt(area of A's full surface). Distances come from the heat method with every
// template vertex as a source, interpolated barycentrically at both ends. #V_B values.
Eigen::VectorXd geodesicErrors(const CorrespondenceDataset& dataset, const CorrespondencePair& pair,
                               const std::vector<int64_t>& match);

// The same on any surface: `surface` (template faces), true and predicted surface points.
Eigen::VectorXd geodesicErrors(const geometry::SurfaceMesh& surface, const std::vector<SurfacePoint>& truth,
                               const std::vector<SurfacePoint>& predicted);

}  // namespace meshattn::train
