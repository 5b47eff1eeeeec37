// Tasks: what a worker computes for a request, as plain values (no gRPC, no tensors).
//
// A TaskSpec names its inputs (meshes already parsed and stored, a pose, a model name) and a
// TaskResult holds named per-vertex arrays plus scalars. The server parses protobuf into a spec
// once, at the edge; the worker pool runs specs; the server streams results back.
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <variant>
#include <vector>

#include "worker/geometry/mesh_validation.h"
#include "worker/geometry/surface_mesh.h"

namespace meshattn::tasks {

// A stored mesh: its id (content hash) and its arrays. With an upload id (MeshStore::put) the
// caller asked for results in that upload's vertex order: the task computes in the stored order
// and the server reorders the rows it streams (server/upload_order.h).
struct MeshRef {
  std::string id;
  std::shared_ptr<const geometry::SurfaceMesh> mesh;
  std::string upload_id = {};
};

// How the operators of a task's meshes are built (one cache key per mesh and these values).
struct OperatorRequest {
  geometry::OperatorMode mode = geometry::OperatorMode::kStrict;
  int eigenpairs = 128;  // Laplacian eigenpairs; HKS and DiffusionNet use them
  // The request left the eigenpairs unset: a task whose model needs none (a PoissonNet on xyz
  // input) computes none, every other task `eigenpairs` (TaskRunner::neededOperators).
  bool eigenpairs_as_needed = false;
};

struct ComputeOperatorsTask {
  MeshRef mesh;
  OperatorRequest operators;
  bool return_eigenvalues = false;
};

enum class DescriptorKind {
  kExactHks,          // HKS from the eigenpairs, no model
  kPredictedHks,      // a model of task "hks"
  kCanonicalSignals,  // a model of task "signals"
  kFeatures,          // the signals model's output, each row normalised to unit length
};

struct DescribeTask {
  MeshRef mesh;
  DescriptorKind kind = DescriptorKind::kExactHks;
  std::string model;   // empty: the task's default model
  int hks_times = 16;  // exact HKS
  bool hks_scaled = false;
  OperatorRequest operators;
};

struct DeformTask {
  MeshRef mesh;
  std::vector<float> pose;  // joints x 3 axis-angle values
  std::string model;        // empty: the default "deform" model
  OperatorRequest operators;
};

struct CorrespondTask {
  MeshRef source, target;
  std::string model;     // a "signals" model; empty: the default one
  bool use_hks = false;  // exact HKS features (times from the source) instead of a model
  int hks_times = 16;
  OperatorRequest operators;
};

using TaskSpec = std::variant<ComputeOperatorsTask, DescribeTask, DeformTask, CorrespondTask>;

// "compute_operators", "describe", "deform", "correspond".
const char* taskKindName(const TaskSpec& spec);
// The mesh a task reports on (Correspond: the target).
const MeshRef& primaryMesh(const TaskSpec& spec);

// A named result array, row-major: rows x columns real values or integer indices (one is empty).
struct ResultArray {
  std::string name;
  int64_t rows = 0;
  int columns = 1;
  std::vector<float> values;
  std::vector<int64_t> indices;
};

// Seconds per operator stage, for the metrics (zero when the operators came from the cache).
struct OperatorStageSeconds {
  std::map<std::string, double> seconds;
};

struct TaskResult {
  std::vector<ResultArray> arrays;
  std::string mesh_id;
  std::string model;  // "name@version", empty when none
  bool operators_cached = true;
  // The operator tiers the task read (geometry::tierName: "intrinsic", "vertex", "eigenpairs"),
  // and those of them it computed (the rest came from the cache).
  std::vector<std::string> operator_tiers;
  std::vector<std::string> operator_tiers_computed;
  OperatorStageSeconds operator_stages;  // computed stages (cache misses only)
  double operator_seconds = 0;           // getting the operators (cache or compute)
  double model_seconds = 0;              // network forward passes
  double compute_seconds = 0;            // the whole task in the worker
  int64_t num_vertices = 0;
  int64_t num_faces = 0;
  std::vector<double> eigenvalues;
  std::map<std::string, double> scalars;

  // Bytes held by the arrays.
  int64_t arrayBytes() const;
};

}  // namespace meshattn::tasks
