#include "worker/geometry/mollification.h"

#include <algorithm>

namespace meshattn::geometry {

MollifiedLengths mollifyEdgeLengths(const EdgeLengths& l, const MollificationOptions& options) {
  MollifiedLengths out;
  out.lengths = l;
  if (l.rows() == 0) return out;
  const double delta = options.factor * l.mean();
  double eps = 0.0;
  for (int64_t f = 0; f < l.rows(); ++f) {
    for (int c = 0; c < 3; ++c) {
      // Violation of l_c < l_a + l_b - delta for the edge opposite corner c.
      eps = std::max(eps, l(f, c) - l(f, (c + 1) % 3) - l(f, (c + 2) % 3) + delta);
    }
  }
  out.epsilon = eps;
  if (eps > 0.0) out.lengths.array() += eps;
  return out;
}

}  // namespace meshattn::geometry
