// Eigenbasis: the k lowest generalized eigenpairs of the Laplace-Beltrami operator,
//   L phi = lambda M phi,  phi^T M phi = I,
// with L the PSD cotan Laplacian (#V x #V) and M the lumped mass (#V).
//
// Solver: block Lanczos on the shift-inverted, mass-symmetrised operator
//   S = M^1/2 (L - sigma M)^-1 M^1/2,  sigma < 0,
// with a CHOLMOD supernodal factor of L - sigma M (blocks of 8 right-hand sides through
// supernodal_solve.h), partial block re-orthogonalisation (Reorthogonalization below; classical
// Gram-Schmidt through tall_skinny_products.h when a block is orthogonalised against the whole
// basis, a second pass when the DGKS test asks for it) and Rayleigh-Ritz on the
// block-banded projection through LAPACK. The basis grows until the k wanted Ritz pairs meet the
// residual tolerance; no restarts are needed for k up to a few hundred. Small problems go straight
// to a dense solver.
//
// L's null space is known when its rows sum to zero (any Laplacian): one constant per connected
// component. Block Lanczos could not resolve it past its block width (an unwelded scan has
// hundreds of components): the C zero modes (constant on one component, M-normalised, largest components
// first) are returned exactly and projected out of every Krylov block, and Lanczos finds the
// k - C others. A mesh with at least k components gets k zero modes and no solve.
#pragma once

#include <Eigen/Core>
#include <cstdint>

#include "worker/geometry/progress.h"
#include "worker/geometry/sparse_matrix.h"

namespace meshattn::geometry {

enum class Reorthogonalization {
  // Projected off the whole basis and subtracted (a second pass when the DGKS test asks for it):
  // the reference.
  kFull,
  // Projected off the whole basis; the subtraction is skipped when the projection is below the
  // bound times the block's smallest singular value.
  kSemi,
  // The older blocks' share is estimated through a random sketch of them (16 columns); the whole
  // basis is read only for a block whose estimate passes the bound.
  kPartial,
};

struct EigenbasisOptions {
  int k = 128;  // eigenpairs wanted (capped at #V)
  // Largest Lanczos block width; k/4 is used when smaller (at least 4). Narrow blocks need fewer
  // basis vectors for the same k (a Krylov space of m vectors has polynomial degree m / width;
  // docs/performance.md has the counts), wide ones fewer solves of more columns.
  int block_size = 8;
  double tolerance = 1e-9;  // relative residual |S x - theta x| / theta of every returned pair
  int max_basis = 0;        // largest Krylov basis; 0: min(#V, max(8k, k + 32 * block width))
  int dense_below = 600;    // #V at or below which a dense solver is used
  uint64_t seed = 7;        // start block (deterministic)
  // How each new block is kept orthogonal to the older blocks (it is always orthogonalised
  // against its two newest blocks). The older blocks' share of it grows from rounding as Ritz
  // vectors converge; below `semi_orthogonality` (relative to the block, see the modes) the basis
  // is semi-orthogonal, which keeps the projected problem's Ritz pairs at working accuracy.
  Reorthogonalization reorthogonalization = Reorthogonalization::kPartial;
  double semi_orthogonality = 1e-9;
};

struct Eigenbasis {
  Eigen::VectorXd values;   // k, ascending, >= 0 (round-off below 0 clamped)
  Eigen::MatrixXd vectors;  // #V x k, M-orthonormal columns
  // Diagnostics.
  int basis_size = 0;         // Krylov vectors used (0 for dense)
  int solves = 0;             // right-hand sides solved with the factor
  double max_residual = 0.0;  // largest relative residual of the returned pairs
  int64_t factor_nonzeros = 0;
  // Blocks that did not pass over the older blocks: for kSemi the subtraction skipped, for
  // kPartial neither projection nor subtraction run.
  int skipped_subtractions = 0;
};

// The solver's peak memory for #V = n, beyond L and M: the Krylov basis grown once by half, the
// projection, the blocks, the factor (up to about 120 nonzeros a row for surface meshes under
// CHOLMOD's ordering), the solve's workspace (64 columns) and the returned vectors twice. An upper estimate, checked
// against measured allocation peaks by operator_set_test and `meshattn-bench operators`.
int64_t eigenbasisPeakBytes(int64_t n, const EigenbasisOptions& options);

// M must be positive (a zero entry is raised to 1e-8 * mean(M), as DiffusionNet does).
// Throws GeometryError(kNumerical) if the solver does not converge within max_basis.
Eigenbasis computeEigenbasis(const SparseMatrix& L, const Eigen::VectorXd& M, const EigenbasisOptions& options = {},
                             const Progress& progress = {});

}  // namespace meshattn::geometry
