#include "worker/geometry/geometry_error.h"

#include <new>

namespace meshattn::geometry {

const char* toString(GeometryErrorKind kind) {
  switch (kind) {
    case GeometryErrorKind::kInvalidMesh:
      return "invalid mesh";
    case GeometryErrorKind::kDegenerate:
      return "degenerate element";
    case GeometryErrorKind::kNonManifold:
      return "non-manifold";
    case GeometryErrorKind::kNumerical:
      return "numerical failure";
    case GeometryErrorKind::kNonFinite:
      return "non-finite output";
    case GeometryErrorKind::kInvalidArgument:
      return "invalid argument";
    case GeometryErrorKind::kCancelled:
      return "cancelled";
  }
  return "unknown";
}

absl::StatusCode statusCode(GeometryErrorKind kind) {
  switch (kind) {
    case GeometryErrorKind::kInvalidMesh:
    case GeometryErrorKind::kDegenerate:
    case GeometryErrorKind::kNonManifold:
    case GeometryErrorKind::kInvalidArgument:
      return absl::StatusCode::kInvalidArgument;
    case GeometryErrorKind::kNumerical:
      return absl::StatusCode::kFailedPrecondition;
    case GeometryErrorKind::kNonFinite:
      return absl::StatusCode::kInternal;
    case GeometryErrorKind::kCancelled:
      return absl::StatusCode::kCancelled;
  }
  return absl::StatusCode::kInternal;
}

absl::Status toStatus(const std::exception& e) {
  if (const auto* g = dynamic_cast<const GeometryError*>(&e)) {
    return absl::Status(statusCode(g->kind()), g->what());
  }
  if (dynamic_cast<const std::bad_alloc*>(&e) != nullptr) {
    return absl::ResourceExhaustedError("out of memory: the request needs more memory than the process can allocate");
  }
  return absl::InternalError(e.what());
}

absl::Status currentExceptionToStatus() {
  try {
    throw;
  } catch (const std::exception& e) {
    return toStatus(e);
  } catch (...) {
    return absl::InternalError("an exception of unknown type");
  }
}

}  // namespace meshattn::geometry
