// Per-vertex colours for scalar results (viridis, piecewise linear through 9 of its samples),
// scaled between the 2nd and 98th percentiles so a few outliers do not wash the map out.
#pragma once

#include <Eigen/Core>

namespace meshattn::client {

// values: #V -> #V x 3 colours in [0, 1].
Eigen::MatrixX3d viridis(const Eigen::VectorXd& values);

// A categorical colour per index (e.g. the matched source vertex), from its position on the
// source's bounding box: index i of `positions` (#V x 3) maps to the normalised xyz.
Eigen::MatrixX3d positionColors(const Eigen::MatrixX3d& positions);

}  // namespace meshattn::client
