#include "worker/geometry/supernodal_solve.h"

#include <omp.h>

#include <algorithm>
#include <cstring>
#include <optional>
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

// Supernode s: its first column, column count, row count, row pattern and values.
struct Supernode {
  int64_t first_column, columns, rows;
  const int* pattern;
  const double* values;
};
inline Supernode supernode(const SupernodalFactor& f, int64_t s) {
  return {f.first_column[s], f.first_column[s + 1] - f.first_column[s], f.row_start[s + 1] - f.row_start[s],
          f.rows + f.row_start[s], f.values + f.value_start[s]};
}

// Forward step of supernode s for L Z = Y, in place on y (n rows of V lane groups, row-major).
template <int V>
inline __attribute__((always_inline)) void forwardSupernode(const SupernodalFactor& f, Lanes* y, int64_t s) {
  constexpr int U = V >= 4 ? 1 : 4 / V;
  const Supernode node = supernode(f, s);
  const Lanes* own = y + node.first_column * V;  // the supernode's columns are consecutive unknowns
  // Row by row: the rows of the diagonal block use the columns solved before them, the rows
  // below use all of them. One load and one store of the target row.
  for (int64_t r = 0; r < node.rows; ++r) {
    Lanes* target = y + static_cast<int64_t>(node.pattern[r]) * V;
    Lanes acc[V];
    for (int v = 0; v < V; ++v) acc[v] = target[v];
    const double* row = node.values + r;
    subtractSum<V, U>(
        acc, r < node.columns ? r : node.columns, [&](int64_t c) { return row[c * node.rows]; },
        [&](int64_t c) { return own + c * V; });
    if (r < node.columns) {
      const double inverse = 1.0 / row[r * node.rows];
      for (int v = 0; v < V; ++v) acc[v] *= inverse;
    }
    for (int v = 0; v < V; ++v) target[v] = acc[v];
  }
}

// Backward step of supernode s for L^T X = Z, in place on y.
template <int V>
inline __attribute__((always_inline)) void backwardSupernode(const SupernodalFactor& f, Lanes* y, int64_t s) {
  constexpr int U = V >= 4 ? 1 : 4 / V;
  const Supernode node = supernode(f, s);
  // Column by column from the last: column c of L is contiguous, and every row it reaches below
  // c is already final (later columns of this supernode, or its ancestors).
  for (int64_t c = node.columns - 1; c >= 0; --c) {
    const double* column = node.values + c * node.rows + c + 1;
    const int* below = node.pattern + c + 1;
    Lanes* target = y + (node.first_column + c) * V;
    Lanes acc[V];
    for (int v = 0; v < V; ++v) acc[v] = target[v];
    subtractSum<V, U>(
        acc, node.rows - c - 1, [&](int64_t r) { return column[r]; },
        [&](int64_t r) { return y + static_cast<int64_t>(below[r]) * V; });
    const double inverse = 1.0 / node.values[c * node.rows + c];
    for (int v = 0; v < V; ++v) target[v] = acc[v] * inverse;
  }
}

// Supernodes [s0, s1) forwards, or (s1, s0] backwards, for V lane groups per row.
#define MESHATTN_SOLVE_CLONE(V)                                                                        \
  __attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default"))) void forwardRange##V(  \
      const SupernodalFactor& f, Lanes* y, int64_t s0, int64_t s1) {                                   \
    for (int64_t s = s0; s < s1; ++s) forwardSupernode<V>(f, y, s);                                    \
  }                                                                                                    \
  __attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default"))) void backwardRange##V( \
      const SupernodalFactor& f, Lanes* y, int64_t s0, int64_t s1) {                                   \
    for (int64_t s = s1 - 1; s >= s0; --s) backwardSupernode<V>(f, y, s);                              \
  }
MESHATTN_SOLVE_CLONE(1)
MESHATTN_SOLVE_CLONE(2)
MESHATTN_SOLVE_CLONE(4)
MESHATTN_SOLVE_CLONE(8)
#undef MESHATTN_SOLVE_CLONE

using RangeStep = void (*)(const SupernodalFactor&, Lanes*, int64_t, int64_t);

// The clone for V lane groups (1, 2, 4 or 8).
RangeStep rangeStep(bool forward, int V) {
  static const RangeStep forwards[] = {forwardRange1, forwardRange2, forwardRange4, forwardRange8};
  static const RangeStep backwards[] = {backwardRange1, backwardRange2, backwardRange4, backwardRange8};
  const int index = V == 1 ? 0 : V == 2 ? 1 : V == 4 ? 2 : 3;
  return forward ? forwards[index] : backwards[index];
}

void forwardRange(int V, const SupernodalFactor& f, Lanes* y, int64_t s0, int64_t s1) {
  rangeStep(true, V)(f, y, s0, s1);
}
void backwardRange(int V, const SupernodalFactor& f, Lanes* y, int64_t s0, int64_t s1) {
  rangeStep(false, V)(f, y, s0, s1);
}

// Columns [first_column[s0], first_column[s1]) of y (V lane groups per row).
inline Lanes* columnsOf(const SupernodalFactor& f, Lanes* y, int64_t s0, int V) { return y + f.first_column[s0] * V; }
inline size_t bytesOf(const SupernodalFactor& f, int64_t s0, int64_t s1, int V) {
  return static_cast<size_t>(f.first_column[s1] - f.first_column[s0]) * V * sizeof(Lanes);
}

// The shared-tree solve (SupernodalSplit) over G groups: the groups' forward steps run in
// parallel, group 0 in place and group g > 0 on its own copy whose top rows start at zero (the
// forward updates are subtractions, so the copy's top rows then hold that group's contribution),
// then the contributions are added and the top runs alone; backwards the top runs first and the
// groups in parallel, in place (they write disjoint rows and only read their own rows and the now
// final top). `copies`: G - 1 workspaces of n rows after one another.
void solveSplit(int V, const SupernodalFactor& f, const SupernodalSplit& split, Lanes* y, Lanes* copies) {
  const int G = static_cast<int>(split.groups.size());
  const int64_t stride = f.n * V;  // Lanes per workspace
  const auto copyOf = [&](int g) { return g == 0 ? y : copies + (g - 1) * stride; };
  for (int g = 1; g < G; ++g) {
    for (const auto& [s0, s1] : split.groups[g])
      std::memcpy(columnsOf(f, copyOf(g), s0, V), columnsOf(f, y, s0, V), bytesOf(f, s0, s1, V));
    for (const auto& [s0, s1] : split.top) std::memset(columnsOf(f, copyOf(g), s0, V), 0, bytesOf(f, s0, s1, V));
  }
#pragma omp parallel num_threads(G)
  {
    // Inside another parallel region the team may be smaller: its threads then take several groups.
    for (int g = omp_get_thread_num(); g < G; g += omp_get_num_threads()) {
      for (const auto& [s0, s1] : split.groups[g]) forwardRange(V, f, copyOf(g), s0, s1);
    }
  }
  for (int g = 1; g < G; ++g) {
    for (const auto& [s0, s1] : split.groups[g])
      std::memcpy(columnsOf(f, y, s0, V), columnsOf(f, copyOf(g), s0, V), bytesOf(f, s0, s1, V));
    for (const auto& [s0, s1] : split.top) {
      Lanes* a = columnsOf(f, y, s0, V);
      const Lanes* b = columnsOf(f, copyOf(g), s0, V);
      const int64_t count = (f.first_column[s1] - f.first_column[s0]) * V;
      for (int64_t i = 0; i < count; ++i) a[i] += b[i];
    }
  }
  for (const auto& [s0, s1] : split.top) forwardRange(V, f, y, s0, s1);
  for (auto it = split.top.rbegin(); it != split.top.rend(); ++it) backwardRange(V, f, y, it->first, it->second);
#pragma omp parallel num_threads(G)
  for (int g = omp_get_thread_num(); g < G; g += omp_get_num_threads()) {
    const auto& ranges = split.groups[g];
    for (auto it = ranges.rbegin(); it != ranges.rend(); ++it) backwardRange(V, f, y, it->first, it->second);
  }
}

// Workspaces up to this size stay with their thread between calls (scratch_buffer.h): a fresh
// workspace pays a first-touch page fault per page, which on tens of MiB can cost more than the
// solve itself.
constexpr size_t kRetainedWorkspaceBytes = size_t{64} << 20;

// The elimination tree of the supernodes, with each subtree's first supernode, size and work
// (columns x rows summed). Empty when the supernodes are not in postorder with contiguous subtrees.
struct SupernodeTree {
  std::vector<int64_t> parent, first, size;
  std::vector<double> work, subtree;
  std::vector<std::vector<int64_t>> children;
  double total = 0.0;
};

std::optional<SupernodeTree> supernodeTree(const SupernodalFactor& f) {
  const int64_t S = f.supernodes;
  std::vector<int64_t> super_of(static_cast<size_t>(f.n));
  for (int64_t s = 0; s < S; ++s)
    for (int64_t c = f.first_column[s]; c < f.first_column[s + 1]; ++c) super_of[c] = s;
  SupernodeTree t;
  t.parent.assign(S, -1);
  t.first.resize(S);
  t.size.assign(S, 1);
  t.work.resize(S);
  t.subtree.resize(S);
  t.children.resize(S);
  for (int64_t s = 0; s < S; ++s) {
    const int64_t ncols = f.first_column[s + 1] - f.first_column[s];
    const int64_t nrows = f.row_start[s + 1] - f.row_start[s];
    t.work[s] = static_cast<double>(ncols) * static_cast<double>(nrows);
    if (nrows > ncols) t.parent[s] = super_of[f.rows[f.row_start[s] + ncols]];
    if (t.parent[s] >= 0 && t.parent[s] <= s) return std::nullopt;  // not a postorder
    t.first[s] = s;
    t.subtree[s] = t.work[s];
  }
  for (int64_t s = 0; s < S; ++s) {
    if (t.parent[s] < 0) continue;
    const int64_t p = t.parent[s];
    t.children[p].push_back(s);
    t.first[p] = std::min(t.first[p], t.first[s]);
    t.size[p] += t.size[s];
    t.subtree[p] += t.subtree[s];
  }
  for (int64_t s = 0; s < S; ++s)
    if (s - t.first[s] + 1 != t.size[s]) return std::nullopt;  // subtrees are not contiguous ranges
  for (int64_t s = 0; s < S; ++s) t.total += t.work[s];
  return t;
}

// Grows the top from the roots, heaviest subtree first, and keeps for every group count b in
// [2, max_bins] the best packing of the subtrees below it into b groups (largest first, each to the
// lightest group): best[b] holds each group's roots, cost[b] the packing's cost (the largest group
// plus the top). One walk serves every count.
void bestPackings(const SupernodeTree& t, int max_bins, std::vector<std::vector<std::vector<int64_t>>>& best,
                  std::vector<double>& cost) {
  const int64_t S = static_cast<int64_t>(t.parent.size());
  best.assign(static_cast<size_t>(max_bins + 1), {});
  cost.assign(static_cast<size_t>(max_bins + 1), t.total);
  std::vector<int64_t> frontier;
  for (int64_t s = 0; s < S; ++s)
    if (t.parent[s] < 0) frontier.push_back(s);
  double top_work = 0.0;
  for (int step = 0; step < 1024 && !frontier.empty() && top_work < 0.5 * t.total; ++step) {
    std::sort(frontier.begin(), frontier.end(), [&](int64_t a, int64_t b) { return t.subtree[a] > t.subtree[b]; });
    for (int bins = 2; bins <= max_bins && frontier.size() >= 2; ++bins) {
      std::vector<std::vector<int64_t>> groups(static_cast<size_t>(bins));
      std::vector<double> load(static_cast<size_t>(bins), 0.0);
      for (const int64_t r : frontier) {
        const size_t g = static_cast<size_t>(std::min_element(load.begin(), load.end()) - load.begin());
        groups[g].push_back(r);
        load[g] += t.subtree[r];
      }
      const double c = *std::max_element(load.begin(), load.end()) + top_work;
      if (c < cost[static_cast<size_t>(bins)]) {
        cost[static_cast<size_t>(bins)] = c;
        best[static_cast<size_t>(bins)] = std::move(groups);
      }
    }
    const int64_t heaviest = frontier.front();
    frontier.erase(frontier.begin());
    top_work += t.work[heaviest];
    frontier.insert(frontier.end(), t.children[heaviest].begin(), t.children[heaviest].end());
  }
}

// The split of one packing (the roots of each group).
SupernodalSplit splitOf(const SupernodeTree& tree, std::vector<std::vector<int64_t>> roots, double cost) {
  SupernodalSplit split;
  if (roots.empty() || cost > 0.8 * tree.total) return split;
  const int64_t S = static_cast<int64_t>(tree.parent.size());
  std::vector<char> in_group(S, 0);
  double grouped = 0.0;
  for (std::vector<int64_t>& group : roots) {
    if (group.empty()) continue;
    std::sort(group.begin(), group.end());
    std::vector<std::pair<int64_t, int64_t>>& ranges = split.groups.emplace_back();
    for (const int64_t r : group) {
      ranges.emplace_back(tree.first[r], r + 1);
      std::fill(in_group.begin() + tree.first[r], in_group.begin() + r + 1, 1);
      grouped += tree.subtree[r];
    }
  }
  if (split.groups.size() < 2) return SupernodalSplit{};
  for (int64_t s = 0; s < S;) {
    if (in_group[s]) {
      ++s;
      continue;
    }
    int64_t e = s;
    while (e < S && !in_group[e]) ++e;
    split.top.emplace_back(s, e);
    s = e;
  }
  split.parallel_fraction = grouped / tree.total;
  split.speedup = tree.total / cost;
  return split;
}

}  // namespace

std::vector<SupernodalSplit> splitsForThreads(const SupernodalFactor& f, int max_threads) {
  std::vector<SupernodalSplit> splits(static_cast<size_t>(std::max(max_threads, 1) + 1));
  if (f.supernodes < 2 || max_threads < 2) return splits;
  const std::optional<SupernodeTree> tree = supernodeTree(f);
  if (!tree) return splits;
  std::vector<std::vector<std::vector<int64_t>>> best;
  std::vector<double> cost;
  bestPackings(*tree, max_threads, best, cost);
  for (int t = 2; t <= max_threads; ++t) {
    const size_t i = static_cast<size_t>(t);
    if (t > 2 && cost[i] >= cost[i - 1]) {
      splits[i] = splits[i - 1];  // the greedy packing found no better cut with another group
      cost[i] = cost[i - 1];
      continue;
    }
    splits[i] = splitOf(*tree, std::move(best[i]), cost[i]);
  }
  return splits;
}

SupernodalSplit splitForThreads(const SupernodalFactor& f, int threads) {
  if (threads < 2) return {};
  return std::move(splitsForThreads(f, threads)[static_cast<size_t>(threads)]);
}

void supernodalSolve(const SupernodalFactor& factor, const Eigen::Ref<const Eigen::MatrixXd>& B,
                     Eigen::Ref<Eigen::MatrixXd> X, int threads) {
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
  const SupernodalSplit* split = nullptr;
  if (factor.splits != nullptr) {
    for (int t = std::min<int>({threads, kSupernodalMaxTreeThreads, static_cast<int>(factor.splits->size()) - 1});
         t >= 2 && split == nullptr; --t) {
      if ((*factor.splits)[static_cast<size_t>(t)].groups.size() >= 2)
        split = &(*factor.splits)[static_cast<size_t>(t)];
    }
  }
  if (split != nullptr) {
    ScratchBuffer copies(ScratchSlot::kSupernodalSolveSecond, bytes * (split->groups.size() - 1),
                         kRetainedWorkspaceBytes);
    solveSplit(V, factor, *split, lanes, reinterpret_cast<Lanes*>(copies.data()));
  } else {
    forwardRange(V, factor, lanes, 0, factor.supernodes);
    backwardRange(V, factor, lanes, 0, factor.supernodes);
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
