#include "worker/geometry/tall_skinny_products.h"

#include <omp.h>

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "worker/geometry/geometry_error.h"
#include "worker/geometry/kernel_path.h"

namespace meshattn::geometry {
namespace {

// 8 doubles; the target clones lower it to one AVX-512, two AVX2 or four SSE2 registers.
typedef double Lanes __attribute__((vector_size(64), aligned(8)));
constexpr int64_t kLanes = 8;
// Rows per block of Q^T W: the block of W (8 columns: 64 KiB) stays in L2 while the tiles of Q
// stream past it.
constexpr int64_t kRowBlock = 1024;
// Below this many multiply-adds a product runs on the calling thread.
constexpr double kParallelWork = 1 << 18;

// Unaligned loads and stores (by reference: a vector return value would change the baseline ABI).
inline void load(Lanes& v, const double* p) { std::memcpy(&v, p, sizeof v); }
inline void store(double* p, const Lanes& v) { std::memcpy(p, &v, sizeof v); }

// part[i * ldpart + j] += lane-wise sums over `len` rows (a multiple of 8) of Q(:, i) .* W(:, j),
// for TQ columns of Q and TW columns of W.
template <int TQ, int TW>
inline __attribute__((always_inline)) void dotTile(const double* q, int64_t ldq, const double* w, int64_t ldw,
                                                   int64_t len, Lanes* part, int64_t ldpart) {
  Lanes acc[TQ][TW] = {};
  for (int64_t r = 0; r < len; r += kLanes) {
    Lanes qv[TQ];
    for (int i = 0; i < TQ; ++i) load(qv[i], q + i * ldq + r);
    for (int j = 0; j < TW; ++j) {
      Lanes wv;
      load(wv, w + j * ldw + r);
      for (int i = 0; i < TQ; ++i) acc[i][j] += qv[i] * wv;
    }
  }
  for (int i = 0; i < TQ; ++i)
    for (int j = 0; j < TW; ++j) part[i * ldpart + j] += acc[i][j];
}

template <int TW>
inline __attribute__((always_inline)) void dotTiles(const double* q, int64_t ldq, int64_t p, const double* w,
                                                    int64_t ldw, int64_t len, Lanes* part, int64_t ldpart) {
  int64_t i = 0;
  for (; i + 3 <= p; i += 3) dotTile<3, TW>(q + i * ldq, ldq, w, ldw, len, part + i * ldpart, ldpart);
  if (p - i == 2) dotTile<2, TW>(q + i * ldq, ldq, w, ldw, len, part + i * ldpart, ldpart);
  if (p - i == 1) dotTile<1, TW>(q + i * ldq, ldq, w, ldw, len, part + i * ldpart, ldpart);
}

// Lane-wise partial sums of Q^T W over rows [r0, r1) (a multiple of 8 long) into part (p x b).
__attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default"))) void transposeTimesRows(
    const double* Q, int64_t ldq, int64_t p, const double* W, int64_t ldw, int64_t b, int64_t r0, int64_t r1,
    Lanes* part) {
  for (int64_t rb = r0; rb < r1; rb += kRowBlock) {
    const int64_t len = std::min(kRowBlock, r1 - rb);
    for (int64_t j = 0; j < b;) {
      const double* q = Q + rb;
      const double* w = W + j * ldw + rb;
      Lanes* out = part + j;
      if (b - j >= 8) {
        dotTiles<8>(q, ldq, p, w, ldw, len, out, b);
        j += 8;
      } else if (b - j >= 4) {
        dotTiles<4>(q, ldq, p, w, ldw, len, out, b);
        j += 4;
      } else if (b - j >= 2) {
        dotTiles<2>(q, ldq, p, w, ldw, len, out, b);
        j += 2;
      } else {
        dotTiles<1>(q, ldq, p, w, ldw, len, out, b);
        j += 1;
      }
    }
  }
}

// W(rows, j..j+TW) += alpha * Q(rows, :) H(:, j..j+TW) for TR lane groups of rows.
template <int TR, int TW>
inline __attribute__((always_inline)) void productTile(const double* q, int64_t ldq, int64_t p, const double* h,
                                                       int64_t ldh, double* w, int64_t ldw, double alpha) {
  Lanes acc[TR][TW] = {};
  for (int64_t i = 0; i < p; ++i) {
    Lanes qv[TR];
    for (int t = 0; t < TR; ++t) load(qv[t], q + i * ldq + t * kLanes);
    for (int j = 0; j < TW; ++j) {
      const double hij = h[j * ldh + i];
      for (int t = 0; t < TR; ++t) acc[t][j] += qv[t] * hij;
    }
  }
  for (int j = 0; j < TW; ++j)
    for (int t = 0; t < TR; ++t) {
      double* target = w + j * ldw + t * kLanes;
      Lanes current;
      load(current, target);
      store(target, current + alpha * acc[t][j]);
    }
}

template <int TR>
inline __attribute__((always_inline)) void productStrip(const double* q, int64_t ldq, int64_t p, const double* h,
                                                        int64_t ldh, int64_t b, double* w, int64_t ldw, double alpha) {
  int64_t j = 0;
  for (; j + 8 <= b; j += 8) productTile<TR, 8>(q, ldq, p, h + j * ldh, ldh, w + j * ldw, ldw, alpha);
  for (; j + 4 <= b; j += 4) productTile<TR, 4>(q, ldq, p, h + j * ldh, ldh, w + j * ldw, ldw, alpha);
  for (; j < b; ++j) productTile<TR, 1>(q, ldq, p, h + j * ldh, ldh, w + j * ldw, ldw, alpha);
}

// W(r0..r1, :) += alpha Q(r0..r1, :) H, r1 - r0 a multiple of 8.
__attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default"))) void addProductRows(
    const double* Q, int64_t ldq, int64_t p, const double* H, int64_t ldh, int64_t b, double* W, int64_t ldw,
    double alpha, int64_t r0, int64_t r1) {
  int64_t r = r0;
  for (; r + 3 * kLanes <= r1; r += 3 * kLanes) productStrip<3>(Q + r, ldq, p, H, ldh, b, W + r, ldw, alpha);
  for (; r + kLanes <= r1; r += kLanes) productStrip<1>(Q + r, ldq, p, H, ldh, b, W + r, ldw, alpha);
}

// W(r0..r1, :) = W(r0..r1, :) T, r1 - r0 a multiple of 8: each strip is copied out, then rebuilt.
__attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default"))) void multiplyRowsInPlace(
    double* W, int64_t ldw, int64_t b, const double* T, int64_t ldt, int64_t r0, int64_t r1, double* strip) {
  int64_t r = r0;
  const auto rebuild = [&](int64_t rows) {
    for (int64_t j = 0; j < b; ++j) {
      std::memcpy(strip + j * rows, W + j * ldw + r, static_cast<size_t>(rows) * sizeof(double));
      std::memset(W + j * ldw + r, 0, static_cast<size_t>(rows) * sizeof(double));
    }
  };
  for (; r + 3 * kLanes <= r1; r += 3 * kLanes) {
    rebuild(3 * kLanes);
    productStrip<3>(strip, 3 * kLanes, b, T, ldt, b, W + r, ldw, 1.0);
  }
  for (; r + kLanes <= r1; r += kLanes) {
    rebuild(kLanes);
    productStrip<1>(strip, kLanes, b, T, ldt, b, W + r, ldw, 1.0);
  }
}

int threadsFor(double work) { return work < kParallelWork ? 1 : std::max(1, omp_get_max_threads()); }

// Thread t's share of `groups` groups of `size` rows.
inline int64_t shareBegin(int64_t groups, int64_t size, int t, int threads) { return groups * t / threads * size; }

// Runs fn(first_row, end_row) on each thread over its share of the first n - n % 8 rows, in whole
// 24-row strips (the last thread also takes the 8-row groups after the last strip), and returns
// that row count; the caller finishes the remaining rows.
template <typename Fn>
int64_t forStripShares(int64_t n, double work, Fn&& fn) {
  constexpr int64_t kStrip = 3 * kLanes;
  const int64_t vector_rows = n - n % kLanes;
  const int threads = threadsFor(work);
#pragma omp parallel num_threads(threads)
  {
    const int t = omp_get_thread_num();
    const int64_t strips = vector_rows / kStrip;
    const int64_t r0 = shareBegin(strips, kStrip, t, threads);
    const int64_t r1 = t + 1 == threads ? vector_rows : shareBegin(strips, kStrip, t + 1, threads);
    fn(r0, r1);
  }
  return vector_rows;
}

}  // namespace

Eigen::MatrixXd transposeTimes(const Eigen::Ref<const Eigen::MatrixXd>& Q, const Eigen::Ref<const Eigen::MatrixXd>& W) {
  if (Q.rows() != W.rows()) {
    throw GeometryError(GeometryErrorKind::kInvalidArgument, "transposeTimes: Q has " + std::to_string(Q.rows()) +
                                                                 " rows but W has " + std::to_string(W.rows()));
  }
  if (kernelPath() == KernelPath::kReference) return Q.transpose() * W;  // BLAS dgemm
  const int64_t n = Q.rows(), p = Q.cols(), b = W.cols();
  Eigen::MatrixXd C = Eigen::MatrixXd::Zero(p, b);
  if (p == 0 || b == 0) return C;
  const int64_t vector_rows = n - n % kLanes;
  const int threads = threadsFor(static_cast<double>(n) * p * b);
  std::vector<std::vector<double>> parts(threads);                                 // per thread: p x b lane groups
  for (auto& part : parts) part.assign(static_cast<size_t>(p * b * kLanes), 0.0);  // outside the region: may throw
#pragma omp parallel num_threads(threads)
  {
    const int t = omp_get_thread_num();
    const int64_t groups = vector_rows / kLanes;
    transposeTimesRows(Q.data(), Q.outerStride(), p, W.data(), W.outerStride(), b,
                       shareBegin(groups, kLanes, t, threads), shareBegin(groups, kLanes, t + 1, threads),
                       reinterpret_cast<Lanes*>(parts[t].data()));
  }
  for (int64_t i = 0; i < p; ++i) {
    for (int64_t j = 0; j < b; ++j) {
      double sum = 0.0;
      for (int t = 0; t < threads; ++t) {
        const double* v = parts[t].data() + (i * b + j) * kLanes;
        for (int64_t l = 0; l < kLanes; ++l) sum += v[l];
      }
      for (int64_t r = vector_rows; r < n; ++r) sum += Q(r, i) * W(r, j);
      C(i, j) = sum;
    }
  }
  return C;
}

void addProduct(Eigen::Ref<Eigen::MatrixXd> W, const Eigen::Ref<const Eigen::MatrixXd>& Q,
                const Eigen::Ref<const Eigen::MatrixXd>& H, double alpha) {
  if (W.rows() != Q.rows() || Q.cols() != H.rows() || W.cols() != H.cols()) {
    throw GeometryError(GeometryErrorKind::kInvalidArgument,
                        "addProduct: W is " + std::to_string(W.rows()) + " x " + std::to_string(W.cols()) + ", Q " +
                            std::to_string(Q.rows()) + " x " + std::to_string(Q.cols()) + ", H " +
                            std::to_string(H.rows()) + " x " + std::to_string(H.cols()));
  }
  const int64_t n = Q.rows(), p = Q.cols(), b = W.cols();
  if (n == 0 || b == 0 || p == 0) return;
  if (kernelPath() == KernelPath::kReference) {
    W.noalias() += alpha * (Q * H);
    return;
  }
  const int64_t vector_rows = forStripShares(n, static_cast<double>(n) * p * b, [&](int64_t r0, int64_t r1) {
    addProductRows(Q.data(), Q.outerStride(), p, H.data(), H.outerStride(), b, W.data(), W.outerStride(), alpha, r0,
                   r1);
  });
  for (int64_t r = vector_rows; r < n; ++r)
    for (int64_t j = 0; j < b; ++j) W(r, j) += alpha * Q.row(r).dot(H.col(j));
}

void multiplyInPlace(Eigen::Ref<Eigen::MatrixXd> W, const Eigen::Ref<const Eigen::MatrixXd>& T) {
  const int64_t n = W.rows(), b = W.cols();
  if (T.rows() != b || T.cols() != b) {
    throw GeometryError(GeometryErrorKind::kInvalidArgument, "multiplyInPlace: W has " + std::to_string(b) +
                                                                 " columns but T is " + std::to_string(T.rows()) +
                                                                 " x " + std::to_string(T.cols()));
  }
  if (n == 0 || b == 0) return;
  if (kernelPath() == KernelPath::kReference) {
    W = (W * T).eval();
    return;
  }
  const int64_t vector_rows = forStripShares(n, static_cast<double>(n) * b * b, [&](int64_t r0, int64_t r1) {
    std::vector<double> strip(static_cast<size_t>(3 * kLanes * b));
    multiplyRowsInPlace(W.data(), W.outerStride(), b, T.data(), T.outerStride(), r0, r1, strip.data());
  });
  for (int64_t r = vector_rows; r < n; ++r) W.row(r) = (W.row(r) * T).eval();
}

}  // namespace meshattn::geometry
