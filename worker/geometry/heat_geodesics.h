// Heat-method geodesic distance (Crane, Weischedel and Wardetzky 2013), intrinsic.
//
// 1. heat: (M + t L) u = delta_s with t = time_factor * h^2 (h the mean edge length);
// 2. X = -grad u / |grad u| per face (face_gradient.h frames);
// 3. L phi = D X with the Poisson solver, shifted so that phi(source) = 0.
// The two factors are built once; each query is two multi-RHS solves.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <vector>

#include "worker/geometry/poisson_solver.h"
#include "worker/geometry/sparse_cholesky.h"
#include "worker/geometry/sparse_matrix.h"

namespace meshattn::geometry {

struct HeatGeodesicOptions {
  double time_factor = 1.0;  // t = time_factor * (mean edge length)^2
};

class HeatGeodesicSolver {
 public:
  // L: #V x #V, M: #V, G: 2#F x #V, areas: #F, mean_edge_length: h.
  HeatGeodesicSolver(const SparseMatrix& L, const Eigen::VectorXd& M, const SparseMatrix& G,
                     const Eigen::VectorXd& areas, double mean_edge_length, const HeatGeodesicOptions& options = {});

  // Distance from one source vertex to every vertex (#V). Vertices in other components: -1.
  Eigen::VectorXd distance(int64_t source) const;
  // One column per source: #V x sources.size(); one pair of solves for all of them.
  Eigen::MatrixXd distances(const std::vector<int64_t>& sources) const;

 private:
  SparseMatrix G_;
  SparseMatrix D_;  // #V x 2#F
  Eigen::VectorXd M_;
  std::unique_ptr<SparseCholesky> heat_;
  std::unique_ptr<PoissonSolver> poisson_;
};

}  // namespace meshattn::geometry
