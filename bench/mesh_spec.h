// Benchmark meshes named on the command line: a mesh file (welded on load) or `icosphere:S`.
#pragma once

#include <string>

#include "absl/status/statusor.h"
#include "worker/geometry/surface_mesh.h"

namespace meshattn::bench {

absl::StatusOr<geometry::SurfaceMesh> loadMeshSpec(const std::string& spec);

}  // namespace meshattn::bench
