#include "worker/geometry/sparse_cholesky.h"

#include <cholmod.h>
#include <omp.h>

#include <algorithm>
#include <cstring>
#include <vector>
#include <string>

#include "worker/geometry/geometry_error.h"

namespace meshattn::geometry {
namespace {

// Sets the OpenMP thread count of the calling thread for a scope (OpenBLAS's OpenMP build reads
// it at every call), and restores it.
class ScopedOmpThreads {
 public:
  explicit ScopedOmpThreads(int threads) : previous_(omp_get_max_threads()), active_(threads > 0) {
    if (active_) omp_set_num_threads(threads);
  }
  ~ScopedOmpThreads() {
    if (active_) omp_set_num_threads(previous_);
  }

 private:
  int previous_;
  bool active_;
};

}  // namespace

struct SparseCholesky::Impl {
  cholmod_common common;
  cholmod_factor* factor = nullptr;
  SparseMatrix lower;  // the lower triangle, kept alive for CHOLMOD's view during factorization
  // One workspace per solving thread: a CHOLMOD common plus the solution and scratch arrays that
  // cholmod_solve2 reuses from call to call (no allocation, no page faults in the hot loop).
  struct Workspace {
    cholmod_common common;
    cholmod_dense* X = nullptr;
    cholmod_dense* Y = nullptr;
    cholmod_dense* E = nullptr;
  };
  std::vector<std::unique_ptr<Workspace>> workspaces;

  Workspace* workspace(size_t index) {
    while (workspaces.size() <= index) {
      auto w = std::make_unique<Workspace>();
      cholmod_start(&w->common);
      w->common.print = 0;
      w->common.error_handler = nullptr;
      workspaces.push_back(std::move(w));
    }
    return workspaces[index].get();
  }
  ~Impl() {
    for (auto& w : workspaces) {
      cholmod_free_dense(&w->X, &w->common);
      cholmod_free_dense(&w->Y, &w->common);
      cholmod_free_dense(&w->E, &w->common);
      cholmod_finish(&w->common);
    }
  }
};

SparseCholesky::SparseCholesky(const SparseMatrix& A, const SparseCholeskyOptions& options)
    : impl_(std::make_unique<Impl>()), n_(A.rows()), options_(options) {
  if (A.rows() != A.cols()) {
    throw GeometryError(GeometryErrorKind::kInvalidArgument, "SparseCholesky needs a square matrix, got " +
                                                                 std::to_string(A.rows()) + " x " +
                                                                 std::to_string(A.cols()));
  }
  cholmod_start(&impl_->common);
  impl_->common.supernodal = CHOLMOD_SUPERNODAL;
  impl_->common.final_ll = 1;
  impl_->common.print = 0;
  impl_->common.error_handler = nullptr;
  impl_->lower = A.triangularView<Eigen::Lower>();
  impl_->lower.makeCompressed();
  cholmod_sparse view;
  std::memset(&view, 0, sizeof view);
  view.nrow = view.ncol = static_cast<size_t>(n_);
  view.nzmax = static_cast<size_t>(impl_->lower.nonZeros());
  view.p = impl_->lower.outerIndexPtr();
  view.i = impl_->lower.innerIndexPtr();
  view.x = impl_->lower.valuePtr();
  view.stype = -1;
  view.itype = CHOLMOD_INT;
  view.xtype = CHOLMOD_REAL;
  view.dtype = CHOLMOD_DOUBLE;
  view.sorted = 1;
  view.packed = 1;
  impl_->factor = cholmod_analyze(&view, &impl_->common);
  if (impl_->factor == nullptr) {
    const int status = impl_->common.status;
    cholmod_finish(&impl_->common);
    throw GeometryError(GeometryErrorKind::kNumerical,
                        "CHOLMOD analysis failed (status " + std::to_string(status) + ")");
  }
  {
    ScopedOmpThreads threads(options_.factor_threads);
    cholmod_factorize(&view, impl_->factor, &impl_->common);
  }
  const bool ok = impl_->common.status == CHOLMOD_OK && impl_->factor->minor == impl_->factor->n;
  if (!ok) {
    const auto minor = impl_->factor->minor;
    const int status = impl_->common.status;
    cholmod_free_factor(&impl_->factor, &impl_->common);
    cholmod_finish(&impl_->common);
    throw GeometryError(GeometryErrorKind::kNumerical,
                        status == CHOLMOD_NOT_POSDEF
                            ? "matrix is not positive definite (Cholesky failed at column " +
                                  std::to_string(minor) + ")"
                            : "CHOLMOD factorization failed (status " + std::to_string(status) + ")");
  }
  factor_nonzeros_ = impl_->factor->is_super ? static_cast<int64_t>(impl_->factor->xsize)
                                             : static_cast<int64_t>(impl_->factor->nzmax);
  impl_->lower = SparseMatrix();  // CHOLMOD keeps its own copy of the factor
}

SparseCholesky::~SparseCholesky() {
  if (impl_ && impl_->factor) {
    cholmod_free_factor(&impl_->factor, &impl_->common);
    cholmod_finish(&impl_->common);
  }
}

Eigen::MatrixXd SparseCholesky::solve(const Eigen::Ref<const Eigen::MatrixXd>& B) const {
  if (B.rows() != n_) {
    throw GeometryError(GeometryErrorKind::kInvalidArgument, "right-hand side has " + std::to_string(B.rows()) +
                                                                 " rows, the factor " + std::to_string(n_));
  }
  const int64_t m = B.cols();
  Eigen::MatrixXd X(n_, m);
  if (m == 0) return X;
  std::lock_guard<std::mutex> lock(mutex_);
  const int max_threads = options_.solve_threads > 0 ? options_.solve_threads : omp_get_max_threads();
  // Narrow solves are split so that every thread gets a chunk.
  const int64_t chunk = std::clamp<int64_t>((m + max_threads - 1) / max_threads, 1, std::max(1, options_.solve_chunk));
  const int64_t chunks = (m + chunk - 1) / chunk;
  const int threads = static_cast<int>(std::min<int64_t>(chunks, max_threads));
  for (int t = 0; t < threads; ++t) impl_->workspace(static_cast<size_t>(t));
  bool failed = false;
  int status = CHOLMOD_OK;
#pragma omp parallel for num_threads(threads) schedule(dynamic, 1)
  for (int64_t c = 0; c < chunks; ++c) {
    ScopedOmpThreads single(1);  // one BLAS thread per chunk: the chunks are the parallelism
    Impl::Workspace* w = impl_->workspaces[static_cast<size_t>(omp_get_thread_num())].get();
    const int64_t first = c * chunk, width = std::min(chunk, m - first);
    // A view of B's columns (CHOLMOD reads B through its leading dimension; it does not write it).
    cholmod_dense view;
    std::memset(&view, 0, sizeof view);
    view.nrow = static_cast<size_t>(n_);
    view.ncol = static_cast<size_t>(width);
    view.d = static_cast<size_t>(B.outerStride());
    view.nzmax = view.d * view.ncol;
    view.x = const_cast<double*>(B.data() + first * B.outerStride());
    view.xtype = CHOLMOD_REAL;
    view.dtype = CHOLMOD_DOUBLE;
    if (!cholmod_solve2(CHOLMOD_A, impl_->factor, &view, nullptr, &w->X, nullptr, &w->Y, &w->E, &w->common)) {
#pragma omp critical
      {
        failed = true;
        status = w->common.status;
      }
      continue;
    }
    X.middleCols(first, width) = Eigen::Map<Eigen::MatrixXd, 0, Eigen::OuterStride<>>(
        static_cast<double*>(w->X->x), n_, width, Eigen::OuterStride<>(static_cast<Eigen::Index>(w->X->d)));
  }
  if (failed) {
    throw GeometryError(GeometryErrorKind::kNumerical, "CHOLMOD solve failed (status " + std::to_string(status) + ")");
  }
  return X;
}

}  // namespace meshattn::geometry
