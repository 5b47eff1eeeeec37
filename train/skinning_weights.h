// Skinning weights from per-vertex (joint, weight) lists, shared by the GLB and IQM loaders:
// weights normalised to sum 1; a vertex with none is bound to the joint whose bind-pose origin
// is nearest to it.
#pragma once

#include <Eigen/SparseCore>
#include <utility>
#include <vector>

#include "train/skinned_character.h"

namespace meshattn::train {

// V: #V x 3; influences: #V lists of (joint, weight >= 0). Returns #V x #J.
Eigen::SparseMatrix<double, Eigen::RowMajor> normalizedWeights(
    const geometry::Vertices& V, const std::vector<std::vector<std::pair<int, double>>>& influences,
    const std::vector<Joint>& joints);

// Welds the loaded triangle soup by position (vertices split only by UV seams or per-corner
// storage), sets it as the character's rest mesh, and gives each welded vertex the normalised
// weights of its first copy. `influences`: one list per soup vertex.
void setWeldedRest(SkinnedCharacter& c, const geometry::SurfaceMesh& soup,
                   const std::vector<std::vector<std::pair<int, double>>>& influences);

}  // namespace meshattn::train
