#include "worker/nn/mesh_tensors.h"

#include <torch/torch.h>

#include <vector>

namespace meshattn::nn {
namespace {

std::shared_ptr<const SparseF> toFloat(const geometry::SparseMatrix& A, double scale = 1.0) {
  auto out = std::make_shared<SparseF>((A * scale).cast<float>());
  out->makeCompressed();
  return out;
}

}  // namespace

torch::Tensor toTensor(const Eigen::Ref<const Eigen::MatrixXd>& m, torch::Dtype dtype) {
  // Eigen is column-major: copy through a row-major double matrix, then convert.
  const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> r = m;
  return torch::from_blob(const_cast<double*>(r.data()), {r.rows(), r.cols()}, torch::kFloat64).to(dtype, false, true);
}

MeshTensors makeMeshTensors(const geometry::SurfaceMesh& mesh, const geometry::OperatorSet& ops, double s,
                            const Eigen::RowVector3d& centre) {
  const double inv = 1.0 / s;
  MeshTensors t;
  t.num_vertices = ops.num_vertices;
  t.num_faces = ops.faces.rows();
  t.positions = toTensor((mesh.V.rowwise() - centre) * s);
  t.faces =
      torch::from_blob(const_cast<int32_t*>(ops.faces.data()), {ops.faces.rows(), 3}, torch::kInt32).to(torch::kLong);
  t.mass = toTensor(ops.M * (s * s)).squeeze(1);
  t.face_areas = toTensor(ops.face_areas * (s * s)).squeeze(1);
  t.gradient = toFloat(ops.G, inv);
  t.gradient_t = toFloat(geometry::SparseMatrix(ops.G.transpose()), inv);
  {
    const int64_t f = t.num_faces;
    Eigen::VectorXd rows_area(2 * f);
    for (int64_t i = 0; i < f; ++i) rows_area[2 * i] = rows_area[2 * i + 1] = ops.face_areas[i];
    const geometry::SparseMatrix D = ops.G.transpose() * rows_area.asDiagonal();
    t.divergence = toFloat(D, inv * s * s);  // gradients scale by 1/s, areas by s^2
    t.divergence_t = toFloat(geometry::SparseMatrix(D.transpose()), inv * s * s);
    std::vector<Eigen::Triplet<double>> corners;
    corners.reserve(static_cast<size_t>(3 * f));
    for (int64_t i = 0; i < f; ++i) {
      for (int c = 0; c < 3; ++c) corners.emplace_back(static_cast<int>(i), ops.faces(i, c), 1.0 / 3.0);
    }
    geometry::SparseMatrix average(f, t.num_vertices);
    average.setFromTriplets(corners.begin(), corners.end());
    t.face_average = toFloat(average);
    t.face_average_t = toFloat(geometry::SparseMatrix(average.transpose()));
  }
  if (ops.vertex_gradient.grad_x.size() > 0) {
    t.grad_x = toFloat(ops.vertex_gradient.grad_x, inv);
    t.grad_x_t = toFloat(geometry::SparseMatrix(ops.vertex_gradient.grad_x.transpose()), inv);
    t.grad_y = toFloat(ops.vertex_gradient.grad_y, inv);
    t.grad_y_t = toFloat(geometry::SparseMatrix(ops.vertex_gradient.grad_y.transpose()), inv);
  }
  if (ops.eigenbasis.values.size() > 0) {
    t.eigenvalues = toTensor(ops.eigenbasis.values * (inv * inv)).squeeze(1);
    t.eigenvectors = toTensor(ops.eigenbasis.vectors * inv);
    t.eigenvectors_mass_t = (t.eigenvectors * t.mass.unsqueeze(1)).t().contiguous();
  }
  t.poisson = std::make_shared<const geometry::PoissonSolver>(ops.L, ops.M);
  return t;
}

}  // namespace meshattn::nn
