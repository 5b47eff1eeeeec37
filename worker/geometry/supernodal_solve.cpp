#include "worker/geometry/supernodal_solve.h"

#include <algorithm>
#include <cstring>
#include <string>

#include "worker/geometry/geometry_error.h"
#include "worker/geometry/scratch_buffer.h"

namespace meshattn::geometry {
namespace {

// 8 doubles; the target clones lower it to one AVX-512, two AVX2 or four SSE2 registers.
typedef double Lanes __attribute__((vector_size(64), aligned(8)));
constexpr int64_t kLanes = 8;

// acc -= sum_t coefficient(t) * vector(t) for t < count, over U interleaved partial sums: with
// one lane group per row a single chain of fused multiply-adds would wait on its own latency.
template <int V, int U, typename Coefficient, typename Vector>
inline __attribute__((always_inline)) void subtractSum(Lanes* acc, int64_t count, Coefficient coefficient,
                                                       Vector vector) {
  Lanes part[U][V] = {};
  int64_t t = 0;
  for (; t + U <= count; t += U) {
    for (int u = 0; u < U; ++u) {
      const double l = coefficient(t + u);
      const Lanes* x = vector(t + u);
      for (int v = 0; v < V; ++v) part[u][v] += l * x[v];
    }
  }
  for (; t < count; ++t) {
    const double l = coefficient(t);
    const Lanes* x = vector(t);
    for (int v = 0; v < V; ++v) part[0][v] += l * x[v];
  }
  for (int u = 0; u < U; ++u)
    for (int v = 0; v < V; ++v) acc[v] -= part[u][v];
}

// Forward L Z = Y, then backward L^T X = Z, in place on y (n rows of V lane groups, row-major).
template <int V>
inline __attribute__((always_inline)) void solveInPlace(const SupernodalFactor& f, Lanes* y) {
  constexpr int U = V >= 4 ? 1 : 4 / V;
  for (int64_t s = 0; s < f.supernodes; ++s) {
    const int64_t k1 = f.first_column[s];
    const int64_t ncols = f.first_column[s + 1] - k1;
    const int64_t nrows = f.row_start[s + 1] - f.row_start[s];
    const int* rows = f.rows + f.row_start[s];
    const double* values = f.values + f.value_start[s];
    const Lanes* own = y + k1 * V;  // the supernode's columns are consecutive unknowns
    // Row by row: the rows of the diagonal block use the columns solved before them, the rows
    // below use all of them. One load and one store of the target row.
    for (int64_t r = 0; r < nrows; ++r) {
      Lanes* target = y + static_cast<int64_t>(rows[r]) * V;
      Lanes acc[V];
      for (int v = 0; v < V; ++v) acc[v] = target[v];
      const double* row = values + r;
      subtractSum<V, U>(
          acc, r < ncols ? r : ncols, [&](int64_t c) { return row[c * nrows]; },
          [&](int64_t c) { return own + c * V; });
      if (r < ncols) {
        const double inverse = 1.0 / row[r * nrows];
        for (int v = 0; v < V; ++v) acc[v] *= inverse;
      }
      for (int v = 0; v < V; ++v) target[v] = acc[v];
    }
  }
  for (int64_t s = f.supernodes - 1; s >= 0; --s) {
    const int64_t k1 = f.first_column[s];
    const int64_t ncols = f.first_column[s + 1] - k1;
    const int64_t nrows = f.row_start[s + 1] - f.row_start[s];
    const int* rows = f.rows + f.row_start[s];
    const double* values = f.values + f.value_start[s];
    // Column by column from the last: column c of L is contiguous, and every row it reaches below
    // c is already final (later columns of this supernode, or later supernodes).
    for (int64_t c = ncols - 1; c >= 0; --c) {
      const double* column = values + c * nrows + c + 1;
      const int* below = rows + c + 1;
      Lanes* target = y + (k1 + c) * V;
      Lanes acc[V];
      for (int v = 0; v < V; ++v) acc[v] = target[v];
      subtractSum<V, U>(
          acc, nrows - c - 1, [&](int64_t r) { return column[r]; },
          [&](int64_t r) { return y + static_cast<int64_t>(below[r]) * V; });
      const double inverse = 1.0 / values[c * nrows + c];
      for (int v = 0; v < V; ++v) target[v] = acc[v] * inverse;
    }
  }
}

#define MESHATTN_SOLVE_CLONE(V)                                                                       \
  __attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default"))) void solveInPlace##V( \
      const SupernodalFactor& f, Lanes* y) {                                                          \
    solveInPlace<V>(f, y);                                                                            \
  }
MESHATTN_SOLVE_CLONE(1)
MESHATTN_SOLVE_CLONE(2)
MESHATTN_SOLVE_CLONE(4)
MESHATTN_SOLVE_CLONE(8)
#undef MESHATTN_SOLVE_CLONE

// Workspaces up to this size stay with their thread between calls (scratch_buffer.h): a fresh
// 21 MiB workspace (41k unknowns, 64 columns) cost more in first-touch page faults than the solve.
constexpr size_t kRetainedWorkspaceBytes = size_t{64} << 20;

}  // namespace

void supernodalSolve(const SupernodalFactor& factor, const Eigen::Ref<const Eigen::MatrixXd>& B,
                     Eigen::Ref<Eigen::MatrixXd> X) {
  const int64_t n = factor.n, m = B.cols();
  if (B.rows() != n || X.rows() != n || X.cols() != m) {
    throw GeometryError(GeometryErrorKind::kInvalidArgument,
                        "supernodal solve: the factor is " + std::to_string(n) + " x " + std::to_string(n) +
                            " but B is " + std::to_string(B.rows()) + " x " + std::to_string(m) + " and X " +
                            std::to_string(X.rows()) + " x " + std::to_string(X.cols()));
  }
  if (m > kSupernodalSolveMaxColumns) {
    throw GeometryError(GeometryErrorKind::kInvalidArgument, "supernodal solve: at most " +
                                                                 std::to_string(kSupernodalSolveMaxColumns) +
                                                                 " columns per call, got " + std::to_string(m));
  }
  if (m == 0 || n == 0) return;
  const int64_t groups = (m + kLanes - 1) / kLanes;
  const int V = groups == 1 ? 1 : groups == 2 ? 2 : groups <= 4 ? 4 : 8;
  const int64_t width = V * kLanes;
  const size_t bytes = static_cast<size_t>(n * width) * sizeof(double);
  ScratchBuffer buffer(ScratchSlot::kSupernodalSolve, bytes, kRetainedWorkspaceBytes);
  double* y = buffer.data();
  // Y = P B, row-major, padded with zeros. B is read down its columns, 8 at a time, and each row of
  // B lands in one cache line of Y (reading B along the permutation missed the cache on every entry).
  const int* iperm = factor.inverse_permutation;
  if (m < width) {
    for (int64_t k = 0; k < n; ++k) std::memset(y + k * width + m, 0, static_cast<size_t>(width - m) * sizeof(double));
  }
  for (int64_t j0 = 0; j0 < m; j0 += kLanes) {
    const int64_t j1 = std::min(m, j0 + kLanes);
    for (int64_t i = 0; i < n; ++i) {
      double* row = y + static_cast<int64_t>(iperm[i]) * width;
      for (int64_t j = j0; j < j1; ++j) row[j] = B(i, j);
    }
  }
  Lanes* lanes = reinterpret_cast<Lanes*>(y);
  switch (V) {
    case 1:
      solveInPlace1(factor, lanes);
      break;
    case 2:
      solveInPlace2(factor, lanes);
      break;
    case 4:
      solveInPlace4(factor, lanes);
      break;
    default:
      solveInPlace8(factor, lanes);
      break;
  }
  // X = P^T Y, the same way round.
  for (int64_t j0 = 0; j0 < m; j0 += kLanes) {
    const int64_t j1 = std::min(m, j0 + kLanes);
    for (int64_t i = 0; i < n; ++i) {
      const double* row = y + static_cast<int64_t>(iperm[i]) * width;
      for (int64_t j = j0; j < j1; ++j) X(i, j) = row[j];
    }
  }
}

}  // namespace meshattn::geometry
