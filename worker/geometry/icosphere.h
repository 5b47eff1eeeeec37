// Icosphere: the unit sphere as a subdivided icosahedron, the analytic test and benchmark surface.
//
// Level s has 10 * 4^s + 2 vertices (level 5: 10,242; level 6: 40,962) and 20 * 4^s faces, all
// vertices on the unit sphere, faces counter-clockwise seen from outside.
#pragma once

#include "worker/geometry/surface_mesh.h"

namespace meshattn::geometry {

SurfaceMesh icosphere(int subdivisions);

}  // namespace meshattn::geometry
