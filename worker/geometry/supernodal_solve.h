// Supernodal triangular solves: A X = B with a supernodal Cholesky factor P A P^T = L L^T, for
// blocks of right-hand sides.
//
// CHOLMOD's own solve calls BLAS once per supernode and right-hand-side block. Mesh Laplacians have
// thousands of small supernodes, so for the narrow blocks of a block Lanczos (8 columns) that is
// bound by call overhead. This solve keeps the right-hand sides row-major, one row
// of up to 64 doubles per unknown, and walks the factor once forwards and once backwards: every
// stored entry of L is one broadcast and one fused multiply-add per 8 columns. It is built for
// AVX-512, AVX2 and baseline x86-64 and picks the best at run time; SparseCholesky's reference
// path (kernel_path.h) is CHOLMOD's own solve.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <utility>
#include <vector>

namespace meshattn::geometry {

struct SupernodalSplit;

// A read-only view of a supernodal LL^T factor in CHOLMOD's layout. Supernode s holds the columns
// first_column[s] .. first_column[s + 1] - 1 of L; its row pattern is rows[row_start[s] ..
// row_start[s + 1]), the supernode's own columns first and in order, then the rows below; its
// values are column-major (leading dimension: the pattern's length) from values[value_start[s]],
// the upper triangle of the diagonal block unused. P is CHOLMOD's fill-reducing permutation.
struct SupernodalFactor {
  int64_t n = 0;
  int64_t supernodes = 0;
  const int* first_column = nullptr;         // supernodes + 1
  const int* row_start = nullptr;            // supernodes + 1
  const int* value_start = nullptr;          // supernodes + 1
  const int* rows = nullptr;                 // row_start[supernodes]
  const double* values = nullptr;            // value_start[supernodes]
  const int* inverse_permutation = nullptr;  // n: row i of A is row inverse_permutation[i] of P A P^T
  // Optional, for solves that share the tree between threads: splits[t] is the cut for t threads
  // (t >= 2; a cut with fewer than 2 groups, or t past the end, falls back to the largest below).
  const std::vector<SupernodalSplit>* splits = nullptr;
};

// The elimination tree cut for t threads: up to t groups of whole subtrees, each subtree a range
// [first, end) of supernodes (CHOLMOD numbers them in postorder), whose parents all lie in the top;
// the top is the rest, as ascending ranges. The groups' forward and backward steps run in
// parallel, the top's alone.
struct SupernodalSplit {
  std::vector<std::vector<std::pair<int64_t, int64_t>>> groups;  // non-empty groups only
  std::vector<std::pair<int64_t, int64_t>> top;
  double parallel_fraction = 0.0;  // share of the factor's stored entries in the groups
  double speedup = 1.0;            // entries / (largest group's entries + top entries): the ideal gain
};

// The cut for `threads` threads that minimises max(group entries) + top entries. No groups when
// the supernodes are not in postorder or no cut gains at least 1.25x (cost at most 0.8 of the whole).
SupernodalSplit splitForThreads(const SupernodalFactor& factor, int threads);
// The cuts for every thread count up to max_threads in one walk of the tree: element t is
// splitForThreads(factor, t) (elements 0 and 1 hold none).
std::vector<SupernodalSplit> splitsForThreads(const SupernodalFactor& factor, int max_threads);

// The most threads a solve shares the tree between.
constexpr int kSupernodalMaxTreeThreads = 8;

// The most columns one call solves (one row of the workspace: 8 vectors of 8 doubles).
constexpr int64_t kSupernodalSolveMaxColumns = 64;

// X = A^-1 B for B: n x m with m <= kSupernodalSolveMaxColumns. X: n x m, may not alias B. With
// threads >= 2 and splits in the factor, up to `threads` threads share the tree (the cut for
// min(threads, kSupernodalMaxTreeThreads)); otherwise it runs on the calling thread. The result
// does not depend on the thread count beyond the order of the top's additions (float rounding).
// The workspace (n x round_up(m, 8) doubles, once more per extra group) is kept per thread up
// to 64 MiB.
void supernodalSolve(const SupernodalFactor& factor, const Eigen::Ref<const Eigen::MatrixXd>& B,
                     Eigen::Ref<Eigen::MatrixXd> X, int threads = 1);

}  // namespace meshattn::geometry
