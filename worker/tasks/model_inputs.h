// Model inputs: the per-vertex features a served or trained model takes, in one convention.
//
// xyz input: positions centred at the mass-weighted centroid and scaled to unit total area, so a
// model sees the same numbers for a mesh wherever it sits and however large it is; NJF outputs are
// mapped back with the inverse. hks input: the scaled HKS at `in_channels` auto times. The trainer
// and the server both call these functions, so training and serving cannot drift apart.
#pragma once

#include <torch/types.h>

#include <Eigen/Core>

#include "worker/geometry/operator_set.h"
#include "worker/nn/model.h"

namespace meshattn::tasks {

// x' = (x - centre) * scale.
struct Normalization {
  Eigen::RowVector3d centre = Eigen::RowVector3d::Zero();
  double scale = 1.0;
};

// Centre from the lumped mass M (#V), scale 1 / sqrt(total area).
Normalization unitAreaNormalization(const geometry::SurfaceMesh& mesh, const Eigen::VectorXd& M);

// [V, 3] float32 normalised positions.
torch::Tensor normalizedPositions(const geometry::SurfaceMesh& mesh, const Normalization& n);

// V: #V x 3 double, the inverse map of normalised positions [V, 3].
geometry::Vertices denormalizePositions(const torch::Tensor& positions, const Normalization& n);

// [V, config.in_channels] float32 input features. Throws GeometryError(kInvalidArgument) when the
// operators lack what the input needs (eigenpairs for hks) or the input is kCustom.
torch::Tensor modelFeatures(const nn::ModelConfig& config, const geometry::SurfaceMesh& mesh,
                            const geometry::OperatorSet& ops);

}  // namespace meshattn::tasks
