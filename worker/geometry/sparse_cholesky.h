// SparseCholesky: a CHOLMOD supernodal LL^T factor of a sparse SPD matrix, kept for many solves.
//
// The factor is computed once (fill-reducing ordering chosen by CHOLMOD: AMD or METIS); solves
// take any number of right-hand sides at once and run through supernodal_solve.h's kernel, split
// by columns over the threads, or along the elimination tree when the block is one chunk; the
// reference path (kernel_path.h) is CHOLMOD's own solve.
// Concurrent solves on one object are safe (the factor is read-only).
#pragma once

#include <Eigen/Core>
#include <memory>

#include "worker/geometry/sparse_matrix.h"
#include "worker/geometry/supernodal_solve.h"

namespace meshattn::geometry {

struct SparseCholeskyOptions {
  // BLAS threads during the numeric factorization. Mesh Laplacians have small supernodes, too small
  // for a threaded BLAS to pay off, so one thread is the default.
  int factor_threads = 1;
  // Threads that solve column chunks in parallel (0: the OpenMP default).
  int solve_threads = 0;
  // Most right-hand sides per chunk (at most 64). Wider chunks reuse each factor entry for more
  // columns; the columns are split evenly over the threads, and a block of 8 or fewer is one chunk.
  int solve_chunk = 64;
};

class SparseCholesky {
 public:
  // A: n x n symmetric positive definite (only the lower triangle is read). Throws
  // GeometryError(kNumerical) when A is not positive definite, naming the failing column.
  explicit SparseCholesky(const SparseMatrix& A, const SparseCholeskyOptions& options = {});
  ~SparseCholesky();
  SparseCholesky(const SparseCholesky&) = delete;
  SparseCholesky& operator=(const SparseCholesky&) = delete;

  // B: n x m. Returns X = A^-1 B, n x m. Thread safe.
  Eigen::MatrixXd solve(const Eigen::Ref<const Eigen::MatrixXd>& B) const;

  int64_t size() const { return n_; }
  // The factor's supernodal arrays and its tree splits (valid while this object lives).
  const SupernodalFactor& supernodal() const;
  // Stored entries of the factor L (supernodal blocks counted in full).
  int64_t factorNonzeros() const { return factor_nonzeros_; }
  // Floating-point operations of one solve with m right-hand sides (forward + backward).
  double solveFlops(int64_t m) const { return 4.0 * static_cast<double>(factor_nonzeros_) * m; }

 private:
  Eigen::MatrixXd referenceSolve(const Eigen::Ref<const Eigen::MatrixXd>& B) const;
  struct Impl;
  std::unique_ptr<Impl> impl_;
  int64_t n_ = 0;
  int64_t factor_nonzeros_ = 0;
  SparseCholeskyOptions options_;
};

}  // namespace meshattn::geometry
