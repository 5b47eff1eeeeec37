// SparseCholesky: a CHOLMOD supernodal LL^T factor of a sparse SPD matrix, kept for many solves.
//
// The factor is computed once (fill-reducing ordering chosen by CHOLMOD: AMD or METIS) and solves
// take any number of right-hand sides at once, which CHOLMOD turns into BLAS-3 work. Solves are
// serialised per object (CHOLMOD's workspace lives in its common struct); use one object per
// thread for parallel solves of the same matrix.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <mutex>

#include "worker/geometry/sparse_matrix.h"

namespace meshattn::geometry {

struct SparseCholeskyOptions {
  // BLAS threads during the numeric factorization. 1 is fastest for mesh Laplacians on 2 cores
  // (small supernodes; measured 0.30 s on 1 thread vs 0.81 s on 2 at 41k vertices).
  int factor_threads = 1;
  // Threads that solve column chunks in parallel (0: the OpenMP default). Each chunk runs on one
  // BLAS thread with its own CHOLMOD workspace.
  int solve_threads = 0;
  // Most right-hand sides per chunk. Wider chunks run faster per column (at 41k vertices, 128
  // columns: 8 GFLOP/s in chunks of 4, 20 in chunks of 64, on 2 threads); narrow solves are split
  // evenly over the threads.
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

  // B: n x m. Returns X = A^-1 B, n x m. Thread safe (concurrent calls are serialised).
  Eigen::MatrixXd solve(const Eigen::Ref<const Eigen::MatrixXd>& B) const;

  int64_t size() const { return n_; }
  // Stored entries of the factor L (supernodal blocks counted in full).
  int64_t factorNonzeros() const { return factor_nonzeros_; }
  // Floating-point operations of one solve with m right-hand sides (forward + backward).
  double solveFlops(int64_t m) const { return 4.0 * static_cast<double>(factor_nonzeros_) * m; }

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  mutable std::mutex mutex_;
  int64_t n_ = 0;
  int64_t factor_nonzeros_ = 0;
  SparseCholeskyOptions options_;
};

}  // namespace meshattn::geometry
