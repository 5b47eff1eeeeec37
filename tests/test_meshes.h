// Shared test fixture: small committed meshes (tests/data, see its LICENSE.md) and analytic
// surfaces, loaded once per test binary, so every property runs over all of them.
#pragma once

#include <string>
#include <vector>

#include "worker/geometry/operator_set.h"
#include "worker/geometry/surface_mesh.h"

namespace meshattn::testing {

struct NamedMesh {
  std::string name;
  geometry::SurfaceMesh mesh;
  bool closed = false;
};

// torus.obj, disk.off, two_octahedra.ply, tetrahedron.stl and a level-2 icosphere.
const std::vector<NamedMesh>& testMeshes();

std::string testDataPath(const std::string& file);
// Folder filled by scripts/fetch-test-data (CGAL's data meshes, assimp's test models).
std::string externalDataPath(const std::string& relative);

// A UV sphere (latitude-longitude grid) of radius 1: a very different triangulation of the surface
// the icospheres approximate.
geometry::SurfaceMesh uvSphere(int rings, int segments);

// L, M, G and face areas only (no vertex operators, no eigenpairs).
geometry::OperatorSet basicOperators(const geometry::SurfaceMesh& mesh);

// Random rigid motion applied to V.
geometry::Vertices rigidMotion(const geometry::Vertices& V, unsigned seed);

}  // namespace meshattn::testing
