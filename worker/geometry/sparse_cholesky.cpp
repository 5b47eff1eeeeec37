#include "worker/geometry/sparse_cholesky.h"

#include <cholmod.h>
#include <omp.h>

#include <algorithm>
#include <cstring>
#include <exception>
#include <mutex>
#include <string>
#include <vector>

#include "worker/geometry/geometry_error.h"
#include "worker/geometry/kernel_path.h"
#include "worker/geometry/parallel_exceptions.h"
#include "worker/geometry/scoped_omp_threads.h"
#include "worker/geometry/supernodal_solve.h"

namespace meshattn::geometry {
namespace {

// Factors below this many entries solve on one thread: two parallel regions per solve cost more
// than they save.
constexpr int64_t kSplitMinimumNonzeros = 100000;

}  // namespace

struct SparseCholesky::Impl {
  cholmod_common common;
  std::mutex common_mutex;  // the reference solve's workspace lives in `common`
  cholmod_factor* factor = nullptr;
  SparseMatrix lower;     // the lower triangle, kept alive for CHOLMOD's view during factorization
  SupernodalFactor view;  // the factor's arrays, for the solves
  std::vector<int> inverse_permutation;
  std::vector<SupernodalSplit> splits;  // the elimination tree cuts for shared-tree solves of narrow blocks
};

SparseCholesky::SparseCholesky(const SparseMatrix& A, const SparseCholeskyOptions& options)
    : impl_(std::make_unique<Impl>()), n_(A.rows()), options_(options) {
  if (A.rows() != A.cols()) {
    throw GeometryError(
        GeometryErrorKind::kInvalidArgument,
        "SparseCholesky needs a square matrix, got " + std::to_string(A.rows()) + " x " + std::to_string(A.cols()));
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
    throw GeometryError(
        GeometryErrorKind::kNumerical,
        status == CHOLMOD_NOT_POSDEF
            ? "matrix is not positive definite (Cholesky failed at column " + std::to_string(minor) + ")"
            : "CHOLMOD factorization failed (status " + std::to_string(status) + ")");
  }
  const cholmod_factor* L = impl_->factor;
  if (!L->is_super || !L->is_ll || L->itype != CHOLMOD_INT || L->xtype != CHOLMOD_REAL) {
    cholmod_free_factor(&impl_->factor, &impl_->common);
    cholmod_finish(&impl_->common);
    throw GeometryError(GeometryErrorKind::kNumerical, "CHOLMOD returned a factor that is not supernodal LL^T");
  }
  factor_nonzeros_ = static_cast<int64_t>(L->xsize);
  SupernodalFactor& v = impl_->view;
  v.n = n_;
  v.supernodes = static_cast<int64_t>(L->nsuper);
  v.first_column = static_cast<const int*>(L->super);
  v.row_start = static_cast<const int*>(L->pi);
  v.value_start = static_cast<const int*>(L->px);
  v.rows = static_cast<const int*>(L->s);
  v.values = static_cast<const double*>(L->x);
  const int* permutation = static_cast<const int*>(L->Perm);
  impl_->inverse_permutation.resize(static_cast<size_t>(n_));
  for (int64_t k = 0; k < n_; ++k)
    impl_->inverse_permutation[static_cast<size_t>(permutation[k])] = static_cast<int>(k);
  v.inverse_permutation = impl_->inverse_permutation.data();
  if (factor_nonzeros_ >= kSplitMinimumNonzeros) {
    impl_->splits = splitsForThreads(v, kSupernodalMaxTreeThreads);
    // A cut that leaves most of the work in the top is not worth its parallel regions.
    for (SupernodalSplit& split : impl_->splits) {
      if (split.parallel_fraction < 0.6) split = SupernodalSplit{};
    }
    v.splits = &impl_->splits;
  }
  impl_->lower = SparseMatrix();  // CHOLMOD keeps its own copy of the factor
}

SparseCholesky::~SparseCholesky() {
  if (impl_ && impl_->factor) {
    cholmod_free_factor(&impl_->factor, &impl_->common);
    cholmod_finish(&impl_->common);
  }
}

const SupernodalFactor& SparseCholesky::supernodal() const { return impl_->view; }

Eigen::MatrixXd SparseCholesky::referenceSolve(const Eigen::Ref<const Eigen::MatrixXd>& B) const {
  const Eigen::MatrixXd dense = B;  // CHOLMOD takes a column-major block with leading dimension n
  cholmod_dense b;
  std::memset(&b, 0, sizeof b);
  b.nrow = static_cast<size_t>(n_);
  b.ncol = static_cast<size_t>(dense.cols());
  b.nzmax = b.nrow * b.ncol;
  b.d = b.nrow;
  b.x = const_cast<double*>(dense.data());
  b.xtype = CHOLMOD_REAL;
  b.dtype = CHOLMOD_DOUBLE;
  std::lock_guard<std::mutex> lock(impl_->common_mutex);
  cholmod_dense* x = cholmod_solve(CHOLMOD_A, impl_->factor, &b, &impl_->common);
  if (x == nullptr) {
    throw GeometryError(GeometryErrorKind::kNumerical,
                        "CHOLMOD's solve failed (status " + std::to_string(impl_->common.status) + ")");
  }
  Eigen::MatrixXd X = Eigen::Map<const Eigen::MatrixXd>(static_cast<const double*>(x->x), n_, dense.cols());
  cholmod_free_dense(&x, &impl_->common);
  return X;
}

Eigen::MatrixXd SparseCholesky::solve(const Eigen::Ref<const Eigen::MatrixXd>& B) const {
  if (B.rows() != n_) {
    throw GeometryError(GeometryErrorKind::kInvalidArgument,
                        "right-hand side has " + std::to_string(B.rows()) + " rows, the factor " + std::to_string(n_));
  }
  const int64_t m = B.cols();
  Eigen::MatrixXd X(n_, m);
  if (m == 0) return X;
  if (kernelPath() == KernelPath::kReference) return referenceSolve(B);
  // Columns are split evenly over the threads in chunks of at most solve_chunk, at least 8 columns
  // (the kernel's lanes) each.
  const int max_threads = std::max(1, options_.solve_threads > 0 ? options_.solve_threads : omp_get_max_threads());
  const int64_t limit = std::clamp<int64_t>(options_.solve_chunk, 1, kSupernodalSolveMaxColumns);
  const int64_t per_thread = std::max<int64_t>(8, (m + max_threads - 1) / max_threads);
  const int64_t chunk = std::min(limit, per_thread);
  const int64_t chunks = (m + chunk - 1) / chunk;
  const int threads = static_cast<int>(std::min<int64_t>(chunks, max_threads));
  // A single chunk shares the elimination tree between the threads instead.
  const int tree_threads = chunks == 1 ? max_threads : 1;
  const auto solveChunk = [&](int64_t c) {
    const int64_t first = c * chunk, width = std::min(chunk, m - first);
    supernodalSolve(impl_->view, B.middleCols(first, width), X.middleCols(first, width), tree_threads);
  };
  if (threads == 1) {
    for (int64_t c = 0; c < chunks; ++c) solveChunk(c);
    return X;
  }
  ParallelExceptions errors;  // an allocation failure must not escape the parallel region
#pragma omp parallel for num_threads(threads) schedule(dynamic, 1)
  for (int64_t c = 0; c < chunks; ++c) errors.run([&] { solveChunk(c); });
  errors.rethrow();
  return X;
}

}  // namespace meshattn::geometry
