#include "worker/geometry/mass.h"

#include "worker/geometry/sparse_matrix.h"

namespace meshattn::geometry {

Eigen::VectorXd lumpedMass(const Faces& F, const EdgeLengths& l, const Eigen::VectorXd& areas, int64_t num_vertices,
                           MassType type) {
  Eigen::VectorXd M = Eigen::VectorXd::Zero(num_vertices);
  for (int64_t f = 0; f < F.rows(); ++f) {
    const double A = areas[f];
    if (type == MassType::kBarycentric || !(A > 0.0)) {
      for (int c = 0; c < 3; ++c) M[F(f, c)] += A / 3.0;
      continue;
    }
    // Squared lengths; corner c is obtuse when l_c^2 > l_a^2 + l_b^2.
    const double s0 = l(f, 0) * l(f, 0), s1 = l(f, 1) * l(f, 1), s2 = l(f, 2) * l(f, 2);
    const double sq[3] = {s0, s1, s2};
    int obtuse = -1;
    for (int c = 0; c < 3; ++c)
      if (sq[c] > sq[(c + 1) % 3] + sq[(c + 2) % 3]) obtuse = c;
    if (obtuse >= 0) {
      for (int c = 0; c < 3; ++c) M[F(f, c)] += c == obtuse ? A / 2.0 : A / 4.0;
      continue;
    }
    // Voronoi: corner c gets (l_b^2 cot B + l_a^2 cot A)/8 over its two incident edges, where the
    // edge opposite corner a has length l_a and the cotangent of the angle opposite it.
    for (int c = 0; c < 3; ++c) {
      const int a = (c + 1) % 3, b = (c + 2) % 3;
      const double cot_a = (sq[b] + sq[c] - sq[a]) / (4.0 * A);
      const double cot_b = (sq[a] + sq[c] - sq[b]) / (4.0 * A);
      M[F(f, c)] += (sq[b] * cot_b + sq[a] * cot_a) / 8.0;
    }
  }
  requireFinite(M, "lumped mass");
  return M;
}

}  // namespace meshattn::geometry
