#include "worker/geometry/vertex_gradient.h"

#include <Eigen/Dense>
#include <algorithm>
#include <vector>

#include "worker/geometry/parallel_exceptions.h"

namespace meshattn::geometry {
namespace {

// Row-major adjacency (CSR) of the 1-ring, neighbours sorted and unique.
struct Adjacency {
  std::vector<int64_t> offset;  // #V + 1
  std::vector<int32_t> neighbor;
};

Adjacency oneRing(const Faces& F, int64_t nv) {
  std::vector<int64_t> count(nv + 1, 0);
  for (int64_t f = 0; f < F.rows(); ++f)
    for (int c = 0; c < 3; ++c) count[F(f, c) + 1] += 2;
  for (int64_t v = 0; v < nv; ++v) count[v + 1] += count[v];
  std::vector<int32_t> raw(count[nv]);
  std::vector<int64_t> fill(count.begin(), count.end() - 1);
  for (int64_t f = 0; f < F.rows(); ++f) {
    for (int c = 0; c < 3; ++c) {
      const int32_t v = F(f, c);
      raw[fill[v]++] = F(f, (c + 1) % 3);
      raw[fill[v]++] = F(f, (c + 2) % 3);
    }
  }
  Adjacency adj;
  adj.offset.assign(nv + 1, 0);
  std::vector<int64_t> unique_count(nv, 0);
#pragma omp parallel for schedule(static)
  for (int64_t v = 0; v < nv; ++v) {
    auto begin = raw.begin() + count[v], end = raw.begin() + count[v + 1];
    std::sort(begin, end);
    unique_count[v] = std::unique(begin, end) - begin;
  }
  for (int64_t v = 0; v < nv; ++v) adj.offset[v + 1] = adj.offset[v] + unique_count[v];
  adj.neighbor.resize(adj.offset[nv]);
  for (int64_t v = 0; v < nv; ++v)
    std::copy_n(raw.begin() + count[v], unique_count[v], adj.neighbor.begin() + adj.offset[v]);
  return adj;
}

}  // namespace

VertexGradient vertexGradient(const Vertices& V, const Faces& F, const TangentFrames& frames,
                              const VertexGradientOptions& options) {
  const int64_t nv = V.rows();
  const Adjacency adj = oneRing(F, nv);
  // Row-major CSR with the diagonal entry first: row i holds i and its neighbours.
  using RowMajorSparse = Eigen::SparseMatrix<double, Eigen::RowMajor>;
  RowMajorSparse gx(nv, nv), gy(nv, nv);
  std::vector<int> outer(nv + 1);
  for (int64_t v = 0; v <= nv; ++v) outer[v] = static_cast<int>(adj.offset[v] + v);
  const int64_t nnz = outer[nv];
  gx.resizeNonZeros(nnz);
  gy.resizeNonZeros(nnz);
  std::copy(outer.begin(), outer.end(), gx.outerIndexPtr());
  std::copy(outer.begin(), outer.end(), gy.outerIndexPtr());
  ParallelExceptions errors;  // the per-vertex matrices allocate: nothing may escape the region
#pragma omp parallel for schedule(dynamic, 256)
  for (int64_t i = 0; i < nv; ++i) {
    errors.run([&] {
      const int64_t begin = adj.offset[i], degree = adj.offset[i + 1] - begin;
      const int64_t row = outer[i];
      // Column indices sorted: neighbours below i, then i, then above.
      Eigen::MatrixX2d E(degree, 2);
      const Eigen::RowVector3d p = V.row(i), x = frames.basis_x.row(i), y = frames.basis_y.row(i);
      for (int64_t k = 0; k < degree; ++k) {
        const Eigen::RowVector3d e = V.row(adj.neighbor[begin + k]) - p;
        E(k, 0) = e.dot(x);
        E(k, 1) = e.dot(y);
      }
      Eigen::Matrix2d normal = E.transpose() * E + options.regularization * Eigen::Matrix2d::Identity();
      const Eigen::Matrix<double, 2, Eigen::Dynamic> W = normal.inverse() * E.transpose();  // 2 x degree
      int64_t slot = row;
      bool diagonal_written = false;
      for (int64_t k = 0; k <= degree; ++k) {
        const bool write_diagonal = !diagonal_written && (k == degree || adj.neighbor[begin + k] > i);
        if (write_diagonal) {
          gx.innerIndexPtr()[slot] = static_cast<int>(i);
          gx.valuePtr()[slot] = -W.row(0).sum();
          gy.innerIndexPtr()[slot] = static_cast<int>(i);
          gy.valuePtr()[slot] = -W.row(1).sum();
          ++slot;
          diagonal_written = true;
        }
        if (k == degree) break;
        gx.innerIndexPtr()[slot] = adj.neighbor[begin + k];
        gx.valuePtr()[slot] = W(0, k);
        gy.innerIndexPtr()[slot] = adj.neighbor[begin + k];
        gy.valuePtr()[slot] = W(1, k);
        ++slot;
      }
    });
  }
  errors.rethrow();
  VertexGradient out{SparseMatrix(gx), SparseMatrix(gy)};
  requireFinite(out.grad_x, "vertex gradient x");
  requireFinite(out.grad_y, "vertex gradient y");
  return out;
}

}  // namespace meshattn::geometry
