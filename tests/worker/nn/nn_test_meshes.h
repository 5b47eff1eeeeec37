// Meshes with their network operators for the nn tests, computed once.
#pragma once

#include "tests/test_meshes.h"
#include "worker/geometry/icosphere.h"
#include "worker/geometry/operator_set.h"
#include "worker/nn/mesh_tensors.h"

namespace meshattn::testing {

inline nn::MeshTensors meshTensors(const geometry::SurfaceMesh& mesh, int k = 32) {
  geometry::OperatorOptions o;
  o.eigen.k = k;
  return nn::makeMeshTensors(mesh, geometry::computeOperators(mesh, o));
}

}  // namespace meshattn::testing
