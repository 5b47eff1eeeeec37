#include "worker/geometry/surface_mesh.h"

namespace meshattn::geometry {

BoundingBox boundingBox(const Vertices& V) {
  BoundingBox box;
  if (V.rows() == 0) return box;
  box.min = V.colwise().minCoeff().transpose();
  box.max = V.colwise().maxCoeff().transpose();
  return box;
}

}  // namespace meshattn::geometry
