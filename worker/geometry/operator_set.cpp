#include "worker/geometry/operator_set.h"

#include <chrono>
#include <stdexcept>
#include <string>
#include <vector>

#include "worker/geometry/face_gradient.h"
#include "worker/geometry/geometry_error.h"
#include "worker/geometry/laplacian.h"

namespace meshattn::geometry {
namespace {

using Clock = std::chrono::steady_clock;
double secondsSince(Clock::time_point start) { return std::chrono::duration<double>(Clock::now() - start).count(); }

int64_t sparseBytes(const SparseMatrix& A) {
  if (A.outerSize() == 0) return 0;  // a tier's absent operator
  return static_cast<int64_t>(A.nonZeros()) * (sizeof(double) + sizeof(int)) +
         static_cast<int64_t>(A.outerSize() + 1) * sizeof(int);
}

// The faces operators are built on: all of them, checked; in robust mode without repeated indices.
Faces usableFaces(const SurfaceMesh& mesh, OperatorMode mode) {
  const int64_t nv = mesh.numVertices();
  for (int64_t v = 0; v < nv; ++v) {
    if (!mesh.V.row(v).allFinite()) {
      throw GeometryError(GeometryErrorKind::kInvalidMesh,
                          "vertex " + std::to_string(v) + " has a non-finite coordinate");
    }
  }
  std::vector<int64_t> keep;
  keep.reserve(static_cast<size_t>(mesh.numFaces()));
  for (int64_t f = 0; f < mesh.numFaces(); ++f) {
    for (int c = 0; c < 3; ++c) {
      const int32_t idx = mesh.F(f, c);
      if (idx < 0 || idx >= nv) {
        throw GeometryError(GeometryErrorKind::kInvalidMesh, "face " + std::to_string(f) + " references vertex " +
                                                                 std::to_string(idx) + " but the mesh has " +
                                                                 std::to_string(nv) + " vertices");
      }
    }
    const bool repeated = mesh.F(f, 0) == mesh.F(f, 1) || mesh.F(f, 1) == mesh.F(f, 2) || mesh.F(f, 0) == mesh.F(f, 2);
    if (repeated && mode == OperatorMode::kStrict) {
      throw GeometryError(GeometryErrorKind::kDegenerate,
                          "face " + std::to_string(f) + " repeats a vertex index; robust mode drops such faces");
    }
    if (!repeated) keep.push_back(f);
  }
  if (keep.empty()) throw GeometryError(GeometryErrorKind::kInvalidMesh, "the mesh has no usable faces");
  if (static_cast<int64_t>(keep.size()) == mesh.numFaces()) return mesh.F;
  Faces F(static_cast<Eigen::Index>(keep.size()), 3);
  for (size_t i = 0; i < keep.size(); ++i) F.row(i) = mesh.F.row(keep[i]);
  return F;
}

}  // namespace

int64_t OperatorSet::bytes() const {
  int64_t b = faces.size() * sizeof(int32_t) + (edge_lengths.size() + face_areas.size() + M.size()) * sizeof(double);
  b += sparseBytes(L) + sparseBytes(G) + sparseBytes(vertex_gradient.grad_x) + sparseBytes(vertex_gradient.grad_y);
  b += (frames.normal.size() + frames.basis_x.size() + frames.basis_y.size()) * sizeof(double);
  b += (eigenbasis.values.size() + eigenbasis.vectors.size()) * sizeof(double);
  return b;
}

int64_t estimateOperatorPeakBytes(int64_t vertices, int64_t faces, const OperatorOptions& options) {
  // The sparse operators, their triplets while assembled, edge lengths and face gradients (about
  // 1,000 bytes a vertex with the faces of a closed mesh, 2 per vertex), and for DiffusionNet the
  // normals, frames and complex vertex gradients (about 500 more); both upper estimates.
  int64_t bytes = 200 * vertices + 400 * faces;
  if (options.vertex_operators) bytes += 500 * vertices;
  return bytes + eigenbasisPeakBytes(vertices, options.eigen);
}

const char* tierName(OperatorTier tier) {
  switch (tier) {
    case OperatorTier::kIntrinsic:
      return "intrinsic";
    case OperatorTier::kVertex:
      return "vertex";
    case OperatorTier::kEigenpairs:
      return "eigenpairs";
  }
  return "unknown";
}

std::vector<OperatorTier> operatorTiers(const OperatorOptions& options) {
  std::vector<OperatorTier> tiers = {OperatorTier::kIntrinsic};
  if (options.vertex_operators) tiers.push_back(OperatorTier::kVertex);
  if (options.eigen.k > 0) tiers.push_back(OperatorTier::kEigenpairs);
  return tiers;
}

namespace {

OperatorSet intrinsicOperators(const SurfaceMesh& mesh, const OperatorOptions& options, const Progress& progress) {
  OperatorSet ops;
  ops.num_vertices = mesh.numVertices();
  progress.check("laplacian", 0.0);

  auto start = Clock::now();
  ops.faces = usableFaces(mesh, options.mode);
  const EdgeLengths raw = faceEdgeLengths(mesh.V, ops.faces);
  if (options.mode == OperatorMode::kRobust) {
    MollifiedLengths mollified = mollifyEdgeLengths(raw, options.mollification);
    ops.edge_lengths = std::move(mollified.lengths);
    ops.mollification_epsilon = mollified.epsilon;
  } else {
    ops.edge_lengths = raw;
  }
  ops.face_areas = faceAreas(ops.edge_lengths);
  const EdgeLengths cot = cornerCotangents(ops.edge_lengths, ops.face_areas);
  ops.L = cotanLaplacian(ops.faces, cot, ops.num_vertices);
  ops.timings.laplacian = secondsSince(start);
  progress.check("mass", 0.0);

  start = Clock::now();
  ops.M = lumpedMass(ops.faces, ops.edge_lengths, ops.face_areas, ops.num_vertices, options.mass);
  ops.timings.mass = secondsSince(start);
  progress.check("face_gradient", 0.0);

  start = Clock::now();
  ops.G = faceGradient(ops.faces, ops.edge_lengths, ops.face_areas, ops.num_vertices);
  ops.timings.face_gradient = secondsSince(start);
  return ops;
}

}  // namespace

OperatorSet computeOperatorTier(OperatorTier tier, const SurfaceMesh& mesh, const OperatorOptions& options,
                                const OperatorSet* intrinsic, const Progress& progress) {
  if (tier == OperatorTier::kIntrinsic) return intrinsicOperators(mesh, options, progress);
  if (!intrinsic || intrinsic->num_vertices != mesh.numVertices() || intrinsic->L.rows() != mesh.numVertices()) {
    throw std::invalid_argument(std::string("the ") + tierName(tier) + " operators need the mesh's intrinsic tier");
  }
  OperatorSet ops;
  ops.num_vertices = mesh.numVertices();
  const auto start = Clock::now();
  if (tier == OperatorTier::kVertex) {
    progress.check("frames_gradients", 0.0);
    ops.frames = tangentFrames(vertexNormals(mesh.V, intrinsic->faces, options.normals));
    ops.vertex_gradient = vertexGradient(mesh.V, intrinsic->faces, ops.frames, options.vertex_gradient);
    requireFinite(ops.frames.basis_x, "tangent frames");
    requireFinite(ops.frames.basis_y, "tangent frames");
    ops.timings.frames_gradients = secondsSince(start);
  } else {
    ops.eigenbasis = computeEigenbasis(intrinsic->L, intrinsic->M, options.eigen, progress);
    ops.timings.eigenpairs = secondsSince(start);
  }
  return ops;
}

OperatorSet operatorTierOf(OperatorTier tier, const OperatorSet& ops) {
  OperatorSet part;
  part.num_vertices = ops.num_vertices;
  switch (tier) {
    case OperatorTier::kIntrinsic:
      part.faces = ops.faces;
      part.edge_lengths = ops.edge_lengths;
      part.mollification_epsilon = ops.mollification_epsilon;
      part.face_areas = ops.face_areas;
      part.L = ops.L;
      part.M = ops.M;
      part.G = ops.G;
      part.timings.laplacian = ops.timings.laplacian;
      part.timings.mass = ops.timings.mass;
      part.timings.face_gradient = ops.timings.face_gradient;
      break;
    case OperatorTier::kVertex:
      part.frames = ops.frames;
      part.vertex_gradient = ops.vertex_gradient;
      part.timings.frames_gradients = ops.timings.frames_gradients;
      break;
    case OperatorTier::kEigenpairs:
      part.eigenbasis = ops.eigenbasis;
      part.timings.eigenpairs = ops.timings.eigenpairs;
      break;
  }
  return part;
}

void moveOperatorTier(OperatorTier tier, OperatorSet&& from, OperatorSet& into) {
  into.num_vertices = from.num_vertices;
  switch (tier) {
    case OperatorTier::kIntrinsic:
      into.faces = std::move(from.faces);
      into.edge_lengths = std::move(from.edge_lengths);
      into.mollification_epsilon = from.mollification_epsilon;
      into.face_areas = std::move(from.face_areas);
      into.L = std::move(from.L);
      into.M = std::move(from.M);
      into.G = std::move(from.G);
      into.timings.laplacian = from.timings.laplacian;
      into.timings.mass = from.timings.mass;
      into.timings.face_gradient = from.timings.face_gradient;
      break;
    case OperatorTier::kVertex:
      into.frames = std::move(from.frames);
      into.vertex_gradient = std::move(from.vertex_gradient);
      into.timings.frames_gradients = from.timings.frames_gradients;
      break;
    case OperatorTier::kEigenpairs:
      into.eigenbasis = std::move(from.eigenbasis);
      into.timings.eigenpairs = from.timings.eigenpairs;
      break;
  }
}

OperatorSet computeOperators(const SurfaceMesh& mesh, const OperatorOptions& options, const Progress& progress) {
  OperatorSet ops = intrinsicOperators(mesh, options, progress);
  for (OperatorTier tier : operatorTiers(options)) {
    if (tier != OperatorTier::kIntrinsic)
      moveOperatorTier(tier, computeOperatorTier(tier, mesh, options, &ops, progress), ops);
  }
  progress.check("done", 1.0);
  return ops;
}

}  // namespace meshattn::geometry
