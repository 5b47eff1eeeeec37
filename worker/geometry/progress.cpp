#include "worker/geometry/progress.h"

#include <string>

#include "worker/geometry/geometry_error.h"

namespace meshattn::geometry {

void Progress::check(std::string_view stage, double fraction) const {
  if (report) report(stage, fraction);
  if (is_cancelled && is_cancelled()) {
    throw GeometryError(GeometryErrorKind::kCancelled, "cancelled during " + std::string(stage));
  }
}

}  // namespace meshattn::geometry
