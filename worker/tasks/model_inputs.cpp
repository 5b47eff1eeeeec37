#include "worker/tasks/model_inputs.h"

#include <cmath>

#include "worker/geometry/geometry_error.h"
#include "worker/geometry/heat_kernel_signature.h"
#include "worker/nn/mesh_tensors.h"

namespace meshattn::tasks {

using geometry::GeometryError;
using geometry::GeometryErrorKind;

Normalization unitAreaNormalization(const geometry::SurfaceMesh& mesh, const Eigen::VectorXd& M) {
  Normalization n;
  const double area = M.sum();
  if (!(area > 0.0) || !std::isfinite(area)) {
    throw GeometryError(GeometryErrorKind::kDegenerate, "the mesh has zero total area");
  }
  n.centre = (M.transpose() * mesh.V) / area;
  n.scale = 1.0 / std::sqrt(area);
  return n;
}

torch::Tensor normalizedPositions(const geometry::SurfaceMesh& mesh, const Normalization& n) {
  const Eigen::MatrixXd x = (mesh.V.rowwise() - n.centre) * n.scale;
  return nn::toTensor(x);
}

geometry::Vertices denormalizePositions(const torch::Tensor& positions, const Normalization& n) {
  const torch::Tensor p = positions.to(torch::kFloat64).contiguous();
  const int64_t rows = p.size(0);
  Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>> m(p.data_ptr<double>(), rows, 3);
  geometry::Vertices V = m / n.scale;
  V.rowwise() += n.centre;
  return V;
}

torch::Tensor modelFeatures(const nn::ModelConfig& config, const geometry::SurfaceMesh& mesh,
                            const geometry::OperatorSet& ops) {
  switch (config.input) {
    case nn::InputFeatures::kXyz:
      return normalizedPositions(mesh, unitAreaNormalization(mesh, ops.M));
    case nn::InputFeatures::kHks: {
      if (ops.eigenbasis.values.size() < 2) {
        throw GeometryError(GeometryErrorKind::kInvalidArgument,
                            "an hks-input model needs eigenpairs (eigenpairs >= 2)");
      }
      const Eigen::VectorXd times = geometry::hksTimes(ops.eigenbasis.values, int(config.in_channels));
      geometry::HksOptions hks;
      hks.scaled = true;
      return nn::toTensor(geometry::heatKernelSignature(ops.eigenbasis, times, hks));
    }
    case nn::InputFeatures::kCustom:
      break;
  }
  throw GeometryError(GeometryErrorKind::kInvalidArgument, "a model with custom input features cannot be served");
}

}  // namespace meshattn::tasks
