// Differentiable mesh operators for the networks:
//   sparseApply(A, A^T, x)      y = A x, backward A^T g          (A float sparse, x [n, C] float32)
//   poissonSolve(solver, b)     u = L^+ b with zero mass-weighted mean per component,
//                               backward the solver's exact adjoint with the same factor
// Both run in double inside where it matters (the solve) and return float32.
#pragma once

#include <torch/types.h>

#include <memory>

#include "worker/geometry/poisson_solver.h"
#include "worker/nn/mesh_tensors.h"

namespace meshattn::nn {

torch::Tensor sparseApply(const std::shared_ptr<const SparseF>& A, const std::shared_ptr<const SparseF>& At,
                          const torch::Tensor& x);

// b: [V, C] float32 or float64 (the dtype is kept). Returns [V, C].
torch::Tensor poissonSolve(const std::shared_ptr<const geometry::PoissonSolver>& solver, const torch::Tensor& b);

}  // namespace meshattn::nn
