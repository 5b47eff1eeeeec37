// MeshTensors: one mesh's operators in the form the networks use (float32 tensors, float sparse
// matrices, the shared double-precision Poisson factor), built once from a cached OperatorSet.
#pragma once

#include <torch/types.h>

#include <Eigen/SparseCore>
#include <memory>

#include "worker/geometry/operator_set.h"
#include "worker/geometry/poisson_solver.h"

namespace meshattn::nn {

using SparseF = Eigen::SparseMatrix<float, Eigen::RowMajor>;

struct MeshTensors {
  int64_t num_vertices = 0;
  int64_t num_faces = 0;
  torch::Tensor positions;   // [V, 3] float32
  torch::Tensor faces;       // [F, 3] int64 (the faces the operators were built on)
  torch::Tensor mass;        // [V] float32, lumped
  torch::Tensor face_areas;  // [F] float32
  // Intrinsic face gradient G (2F x V, rows interleaved) and its transpose; the divergence of a
  // face field X is G^T (A2 * X).
  std::shared_ptr<const SparseF> gradient, gradient_t;
  // The same divergence as one operator, D = G^T A2 (V x 2F: each face's area on its two gradient
  // rows), and the face average (F x V, 1/3 per corner), each with its transpose for backward.
  std::shared_ptr<const SparseF> divergence, divergence_t, face_average, face_average_t;
  // DiffusionNet vertex gradients (V x V) and transposes.
  std::shared_ptr<const SparseF> grad_x, grad_x_t, grad_y, grad_y_t;
  torch::Tensor eigenvalues;          // [k] float32
  torch::Tensor eigenvectors;         // [V, k] float32, M-orthonormal
  torch::Tensor eigenvectors_mass_t;  // [k, V] float32, (M Phi)^T: x -> Phi^T M x is one product
  std::shared_ptr<const geometry::PoissonSolver> poisson;
};

// A dense Eigen matrix as a [rows, cols] tensor (a copy) of the given dtype.
torch::Tensor toTensor(const Eigen::Ref<const Eigen::MatrixXd>& m, torch::Dtype dtype = torch::kFloat32);

// Needs ops.L, M, G, face areas; vertex gradients and eigenpairs when present. V: #V x 3.
// The tensors describe the mesh moved by -centre and scaled by `length_scale` (positions
// (V - centre) s, mass and areas s^2, gradients 1/s, eigenvalues 1/s^2, eigenvectors 1/s, so they stay
// M-orthonormal); the Poisson factor is shared as is (L and the mass-mean constraint do not change
// under scaling).
MeshTensors makeMeshTensors(const geometry::SurfaceMesh& mesh, const geometry::OperatorSet& ops,
                            double length_scale = 1.0, const Eigen::RowVector3d& centre = Eigen::RowVector3d::Zero());

}  // namespace meshattn::nn
