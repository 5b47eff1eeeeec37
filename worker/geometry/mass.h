// Lumped (diagonal) vertex mass: each vertex's share of the surface area.
//
//   M: #V, sum_i M_i = total area. A vertex no face uses gets mass 0.
#pragma once

#include <Eigen/Core>

#include "worker/geometry/edge_lengths.h"

namespace meshattn::geometry {

enum class MassType {
  kBarycentric,   // A_f / 3 to each corner (DiffusionNet, PoissonNet)
  kMixedVoronoi,  // Meyer et al. 2003: Voronoi areas, obtuse triangles split 1/2, 1/4, 1/4
};

// F: #F x 3, l: #F x 3 edge lengths, areas: #F. Returns #V.
Eigen::VectorXd lumpedMass(const Faces& F, const EdgeLengths& l, const Eigen::VectorXd& areas, int64_t num_vertices,
                           MassType type = MassType::kBarycentric);

}  // namespace meshattn::geometry
