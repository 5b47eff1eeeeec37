// OperatorSet: every per-mesh operator meshattn's networks use, in three tiers.
//
// The DiffusionNet set (L, M, frames, vertex gradients, eigenpairs) plus PoissonNet's intrinsic
// face gradient and areas. All are built from intrinsic edge lengths (mollified in robust mode), in
// double precision, and every output is checked for NaN and Inf.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "worker/geometry/edge_lengths.h"
#include "worker/geometry/eigenbasis.h"
#include "worker/geometry/mass.h"
#include "worker/geometry/mesh_validation.h"
#include "worker/geometry/mollification.h"
#include "worker/geometry/progress.h"
#include "worker/geometry/sparse_matrix.h"
#include "worker/geometry/surface_mesh.h"
#include "worker/geometry/tangent_frames.h"
#include "worker/geometry/vertex_gradient.h"
#include "worker/geometry/vertex_normals.h"

namespace meshattn::geometry {

struct OperatorOptions {
  OperatorMode mode = OperatorMode::kStrict;  // kRobust: mollify and drop faces with repeated indices
  MollificationOptions mollification;         // used in robust mode
  MassType mass = MassType::kBarycentric;
  NormalWeighting normals = NormalWeighting::kUniform;
  bool vertex_operators = true;  // normals, tangent frames and vertex gradients (DiffusionNet)
  VertexGradientOptions vertex_gradient;
  EigenbasisOptions eigen;  // eigen.k = 0 skips the eigenpairs
};

// The peak memory computeOperators needs for a mesh of `vertices` and `faces` with `options`,
// beyond the mesh itself: the sparse operators, frames and gradients, and the eigensolver's peak
// (eigenbasisPeakBytes). An upper estimate, checked against measured peaks by
// `meshattn-bench operators`; the service reserves it from its memory budget while the operators
// are computed and refuses a request whose estimate exceeds the whole budget.
int64_t estimateOperatorPeakBytes(int64_t vertices, int64_t faces, const OperatorOptions& options);

// Seconds spent per stage.
struct OperatorTimings {
  double laplacian = 0;  // edge lengths, mollification, cotangents, L
  double mass = 0;
  double face_gradient = 0;
  double frames_gradients = 0;  // normals, frames, vertex gradients
  double eigenpairs = 0;
  double total() const { return laplacian + mass + face_gradient + frames_gradients + eigenpairs; }
};

struct OperatorSet {
  int64_t num_vertices = 0;
  Faces faces;               // #F x 3: the faces the operators were built on (robust mode may drop some)
  EdgeLengths edge_lengths;  // #F x 3 (mollified in robust mode)
  double mollification_epsilon = 0.0;
  Eigen::VectorXd face_areas;      // #F
  SparseMatrix L;                  // #V x #V cotan Laplacian (PSD)
  Eigen::VectorXd M;               // #V lumped mass
  SparseMatrix G;                  // 2#F x #V intrinsic face gradient
  TangentFrames frames;            // #V x 3 each (empty if !vertex_operators)
  VertexGradient vertex_gradient;  // #V x #V each (empty if !vertex_operators)
  Eigenbasis eigenbasis;           // k pairs (empty if eigen.k == 0)
  OperatorTimings timings;

  double meanEdgeLength() const { return edge_lengths.size() ? edge_lengths.mean() : 0.0; }
  // Approximate memory held, in bytes.
  int64_t bytes() const;
};

// Throws GeometryError naming the offending element when the mesh cannot give operators in
// options.mode (non-finite coordinates, indices out of range, zero-area faces in strict mode).
OperatorSet computeOperators(const SurfaceMesh& mesh, const OperatorOptions& options = {},
                             const Progress& progress = {});

// The set in tiers, each computed (and cached) only for the tasks that need it:
//   kIntrinsic   faces, edge lengths, face areas, L, M, G: every task (PoissonNet needs no more)
//   kVertex      normals, tangent frames, vertex gradients: DiffusionNet (options.vertex_operators)
//   kEigenpairs  options.eigen.k eigenpairs of (L, M): DiffusionNet, HKS (options.eigen.k > 0)
// computeOperators is the three merged.
enum class OperatorTier { kIntrinsic, kVertex, kEigenpairs };
const char* tierName(OperatorTier tier);  // "intrinsic", "vertex", "eigenpairs"
// The tiers `options` asks for, kIntrinsic first.
std::vector<OperatorTier> operatorTiers(const OperatorOptions& options);
// A set holding only `tier`'s fields (and its timings). kVertex and kEigenpairs are built on the
// intrinsic tier `intrinsic` of the same mesh and options (required for them, unused for kIntrinsic).
OperatorSet computeOperatorTier(OperatorTier tier, const SurfaceMesh& mesh, const OperatorOptions& options,
                                const OperatorSet* intrinsic, const Progress& progress = {});
// A copy of `tier`'s fields of `ops`, the others empty.
OperatorSet operatorTierOf(OperatorTier tier, const OperatorSet& ops);
// Moves `tier`'s fields and timings from `from` into `into`.
void moveOperatorTier(OperatorTier tier, OperatorSet&& from, OperatorSet& into);

}  // namespace meshattn::geometry
