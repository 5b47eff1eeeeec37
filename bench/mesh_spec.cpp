#include "bench/mesh_spec.h"

#include "worker/geometry/icosphere.h"
#include "worker/geometry/mesh_io.h"

namespace meshattn::bench {

absl::StatusOr<geometry::SurfaceMesh> loadMeshSpec(const std::string& spec) {
  if (spec.rfind("icosphere:", 0) == 0) {
    const std::string level = spec.substr(10);
    if (level.empty() || level.find_first_not_of("0123456789") != std::string::npos || level.size() > 1) {
      return absl::InvalidArgumentError("'" + spec + "': icosphere:S takes S from 0 to 9");
    }
    return geometry::icosphere(std::stoi(level));
  }
  geometry::MeshReadOptions read;
  read.weld = true;
  absl::StatusOr<geometry::LoadedMesh> loaded = geometry::readMesh(spec, read);
  if (!loaded.ok()) return loaded.status();
  return std::move(loaded->mesh);
}

}  // namespace meshattn::bench
