// GeometryError: the typed exception of the geometry layer.
//
// Geometry functions throw it when an input cannot give a correct result (an index out of range,
// a degenerate face in strict mode, a factorization that failed, a non-finite output). The
// message names the offending element; `kind` lets the service map it to a status code in one
// place without parsing text.
#pragma once

#include <stdexcept>
#include <string>

#include "absl/status/status.h"

namespace meshattn::geometry {

enum class GeometryErrorKind {
  kInvalidMesh,      // the mesh itself is malformed (indices, non-finite coordinates, ...)
  kDegenerate,       // a degenerate element that strict mode refuses (zero area, needle)
  kNonManifold,      // topology an operator cannot handle
  kNumerical,        // a factorization or an eigensolver failed
  kNonFinite,        // an operator produced NaN or Inf (a bug or an unhandled degeneracy)
  kInvalidArgument,  // an option or an argument out of range
  kCancelled,        // a cancellation check point was hit
};

const char* toString(GeometryErrorKind kind);

class GeometryError : public std::runtime_error {
 public:
  GeometryError(GeometryErrorKind kind, const std::string& message) : std::runtime_error(message), kind_(kind) {}
  GeometryErrorKind kind() const { return kind_; }

 private:
  GeometryErrorKind kind_;
};

// Maps a kind to the absl code the service reports (INVALID_ARGUMENT for bad input, INTERNAL for
// a non-finite output, CANCELLED, ...).
absl::StatusCode statusCode(GeometryErrorKind kind);

// Converts an exception thrown by geometry code into a Status: GeometryError by its kind,
// std::bad_alloc as RESOURCE_EXHAUSTED, any other std::exception as INTERNAL.
absl::Status toStatus(const std::exception& e);

// The same for the exception being handled; call only inside a catch block (catch (...) too:
// an exception of no std type is INTERNAL). For threads where nothing may escape.
absl::Status currentExceptionToStatus();

}  // namespace meshattn::geometry
