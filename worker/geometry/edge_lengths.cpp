#include "worker/geometry/edge_lengths.h"

#include <algorithm>
#include <cmath>
#include <string>

#include "worker/geometry/geometry_error.h"

namespace meshattn::geometry {

EdgeLengths faceEdgeLengths(const Vertices& V, const Faces& F) {
  EdgeLengths l(F.rows(), 3);
#pragma omp parallel for schedule(static)
  for (int64_t f = 0; f < F.rows(); ++f) {
    for (int c = 0; c < 3; ++c) {
      l(f, c) = (V.row(F(f, (c + 2) % 3)) - V.row(F(f, (c + 1) % 3))).norm();
    }
  }
  return l;
}

Eigen::VectorXd faceAreas(const EdgeLengths& l) {
  Eigen::VectorXd A(l.rows());
#pragma omp parallel for schedule(static)
  for (int64_t f = 0; f < l.rows(); ++f) {
    double a = l(f, 0), b = l(f, 1), c = l(f, 2);
    if (a < b) std::swap(a, b);
    if (a < c) std::swap(a, c);
    if (b < c) std::swap(b, c);  // a >= b >= c
    const double p = (a + (b + c)) * (c - (a - b)) * (c + (a - b)) * (a + (b - c));
    A[f] = p > 0.0 ? 0.25 * std::sqrt(p) : 0.0;
  }
  return A;
}

EdgeLengths cornerCotangents(const EdgeLengths& l, const Eigen::VectorXd& areas) {
  EdgeLengths cot(l.rows(), 3);
  int64_t bad = -1;
#pragma omp parallel for schedule(static)
  for (int64_t f = 0; f < l.rows(); ++f) {
    if (!(areas[f] > 0.0)) {
#pragma omp critical
      bad = bad < 0 ? f : std::min(bad, f);
      continue;
    }
    for (int c = 0; c < 3; ++c) {
      const double la = l(f, (c + 1) % 3), lb = l(f, (c + 2) % 3), lc = l(f, c);
      cot(f, c) = (la * la + lb * lb - lc * lc) / (4.0 * areas[f]);
    }
  }
  if (bad >= 0) {
    throw GeometryError(
        GeometryErrorKind::kDegenerate,
        "face " + std::to_string(bad) + " has zero area, so its cotangent weights are undefined; use robust mode");
  }
  return cot;
}

}  // namespace meshattn::geometry
