// Supernodal triangular solves: A X = B with a supernodal Cholesky factor P A P^T = L L^T, for
// blocks of right-hand sides.
//
// CHOLMOD's own solve calls BLAS once per supernode and right-hand-side block. Mesh Laplacians have
// thousands of small supernodes, so for the narrow blocks of a block Lanczos (8 columns) that is
// bound by call overhead. This solve keeps the right-hand sides row-major, one row
// of up to 64 doubles per unknown, and walks the factor once forwards and once backwards: every
// stored entry of L is one broadcast and one fused multiply-add per 8 columns. It is built for
// AVX-512, AVX2 and baseline x86-64 and picks the best at run time.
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
  const SupernodalSplit* split = nullptr;    // optional, for two-thread solves
};

// The elimination tree cut for two threads: two groups of whole subtrees, each subtree a range
// [first, end) of supernodes (CHOLMOD numbers them in postorder), whose parents all lie in the top;
// the top is the rest, as ascending ranges. The groups' forward and backward steps run in
// parallel, the top's alone.
struct SupernodalSplit {
  std::vector<std::pair<int64_t, int64_t>> groups[2];
  std::vector<std::pair<int64_t, int64_t>> top;
  double parallel_fraction = 0.0;  // share of the factor's stored entries in the groups
};

// The cut that minimises max(group entries) + top entries. Empty groups when the supernodes are
// not in postorder or no cut helps.
SupernodalSplit splitForTwoThreads(const SupernodalFactor& factor);

// The most columns one call solves (one row of the workspace: 8 vectors of 8 doubles).
constexpr int64_t kSupernodalSolveMaxColumns = 64;

// X = A^-1 B for B: n x m with m <= kSupernodalSolveMaxColumns. X: n x m, may not alias B. With
// threads >= 2 and a split in the factor, two threads share the tree; otherwise it runs on the
// calling thread. The workspace (n x round_up(m, 8) doubles, twice when split) is kept per thread
// up to 64 MiB.
void supernodalSolve(const SupernodalFactor& factor, const Eigen::Ref<const Eigen::MatrixXd>& B,
                     Eigen::Ref<Eigen::MatrixXd> X, int threads = 1);

}  // namespace meshattn::geometry
