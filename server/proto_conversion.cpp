#include "server/proto_conversion.h"

#include <google/protobuf/util/time_util.h>

#include "absl/strings/str_cat.h"
#include "worker/runtime/status_details.h"
#include "worker/tasks/model_registry.h"

namespace meshattn::server {

namespace {

google::protobuf::Timestamp timestamp(std::chrono::system_clock::time_point t) {
  return google::protobuf::util::TimeUtil::NanosecondsToTimestamp(
      std::chrono::duration_cast<std::chrono::nanoseconds>(t.time_since_epoch()).count());
}

absl::Status needId(const std::string& id, const char* field) {
  if (id.empty()) return runtime::invalidField(field, "is empty; give the id UploadMesh returned");
  return absl::OkStatus();
}

tasks::MeshRef ref(const std::string& id, const std::string& upload_id = {}) {
  return tasks::MeshRef{id, nullptr, upload_id};
}

}  // namespace

absl::StatusOr<UploadSpec> fromProto(const v1::UploadMetadata& m) {
  UploadSpec s;
  switch (m.format()) {
    case v1::MESH_FORMAT_OBJ:
      s.format = UploadFormat::kObj;
      break;
    case v1::MESH_FORMAT_PLY:
      s.format = UploadFormat::kPly;
      break;
    case v1::MESH_FORMAT_OFF:
      s.format = UploadFormat::kOff;
      break;
    case v1::MESH_FORMAT_STL:
      s.format = UploadFormat::kStl;
      break;
    case v1::MESH_FORMAT_RAW:
      s.format = UploadFormat::kRaw;
      break;
    case v1::MESH_FORMAT_GLTF:
      s.format = UploadFormat::kGltf;
      break;
    case v1::MESH_FORMAT_GLB:
      s.format = UploadFormat::kGlb;
      break;
    default:
      return runtime::invalidField("metadata.format", "must name the encoding (OBJ, PLY, OFF, STL, RAW, GLTF or GLB)");
  }
  s.name = m.name();
  s.weld = m.weld();
  s.weld_tolerance = m.weld_tolerance();
  s.total_bytes = m.total_bytes();
  s.raw_vertex_count = m.raw_vertex_count();
  s.raw_face_count = m.raw_face_count();
  s.keep_skin = m.keep_skin();
  return s;
}

absl::StatusOr<tasks::OperatorRequest> fromProto(const v1::OperatorOptions& o) {
  tasks::OperatorRequest r;
  switch (o.mode()) {
    case v1::OPERATOR_MODE_UNSPECIFIED:
    case v1::OPERATOR_MODE_STRICT:
      r.mode = geometry::OperatorMode::kStrict;
      break;
    case v1::OPERATOR_MODE_ROBUST:
      r.mode = geometry::OperatorMode::kRobust;
      break;
    default:
      return runtime::invalidField("operators.mode", absl::StrCat("unknown mode ", int(o.mode())));
  }
  if (o.eigenpairs() < 0) return runtime::invalidField("operators.eigenpairs", "must not be negative");
  r.eigenpairs = o.eigenpairs() == 0 ? 128 : o.eigenpairs();
  r.eigenpairs_as_needed = o.eigenpairs() == 0;
  return r;
}

absl::StatusOr<tasks::TaskSpec> fromProto(const v1::ComputeOperatorsRequest& r) {
  if (absl::Status s = needId(r.mesh_id(), "mesh_id"); !s.ok()) return s;
  absl::StatusOr<tasks::OperatorRequest> ops = fromProto(r.operators());
  if (!ops.ok()) return ops.status();
  return tasks::TaskSpec(tasks::ComputeOperatorsTask{ref(r.mesh_id()), *ops, r.return_eigenvalues()});
}

absl::StatusOr<tasks::TaskSpec> fromProto(const v1::DescribeRequest& r) {
  if (absl::Status s = needId(r.mesh_id(), "mesh_id"); !s.ok()) return s;
  absl::StatusOr<tasks::OperatorRequest> ops = fromProto(r.operators());
  if (!ops.ok()) return ops.status();
  tasks::DescribeTask t;
  t.mesh = ref(r.mesh_id(), r.upload_id());
  switch (r.kind()) {
    case v1::DESCRIPTOR_KIND_EXACT_HKS:
      t.kind = tasks::DescriptorKind::kExactHks;
      break;
    case v1::DESCRIPTOR_KIND_PREDICTED_HKS:
      t.kind = tasks::DescriptorKind::kPredictedHks;
      break;
    case v1::DESCRIPTOR_KIND_CANONICAL_SIGNALS:
      t.kind = tasks::DescriptorKind::kCanonicalSignals;
      break;
    case v1::DESCRIPTOR_KIND_FEATURES:
      t.kind = tasks::DescriptorKind::kFeatures;
      break;
    default:
      return runtime::invalidField("kind", "must be EXACT_HKS, PREDICTED_HKS, CANONICAL_SIGNALS or FEATURES");
  }
  t.model = r.model();
  t.hks_times = r.hks_times() == 0 ? 16 : r.hks_times();
  t.hks_scaled = r.hks_scaled();
  t.operators = *ops;
  return tasks::TaskSpec(t);
}

absl::StatusOr<tasks::TaskSpec> fromProto(const v1::DeformRequest& r) {
  if (absl::Status s = needId(r.mesh_id(), "mesh_id"); !s.ok()) return s;
  absl::StatusOr<tasks::OperatorRequest> ops = fromProto(r.operators());
  if (!ops.ok()) return ops.status();
  tasks::DeformTask t;
  t.mesh = ref(r.mesh_id(), r.upload_id());
  t.pose.assign(r.pose().begin(), r.pose().end());
  t.model = r.model();
  t.operators = *ops;
  return tasks::TaskSpec(t);
}

absl::StatusOr<tasks::TaskSpec> fromProto(const v1::CorrespondRequest& r) {
  if (absl::Status s = needId(r.source_mesh_id(), "source_mesh_id"); !s.ok()) return s;
  if (absl::Status s = needId(r.target_mesh_id(), "target_mesh_id"); !s.ok()) return s;
  absl::StatusOr<tasks::OperatorRequest> ops = fromProto(r.operators());
  if (!ops.ok()) return ops.status();
  tasks::CorrespondTask t;
  t.source = ref(r.source_mesh_id(), r.source_upload_id());
  t.target = ref(r.target_mesh_id(), r.target_upload_id());
  t.model = r.model();
  t.use_hks = r.use_hks();
  t.operators = *ops;
  return tasks::TaskSpec(t);
}

absl::StatusOr<Submission> fromProto(const v1::SubmitJobRequest& r) {
  absl::StatusOr<tasks::TaskSpec> spec = absl::InvalidArgumentError("");
  switch (r.task_case()) {
    case v1::SubmitJobRequest::kComputeOperators:
      spec = fromProto(r.compute_operators());
      break;
    case v1::SubmitJobRequest::kDescribe:
      spec = fromProto(r.describe());
      break;
    case v1::SubmitJobRequest::kDeform:
      spec = fromProto(r.deform());
      break;
    case v1::SubmitJobRequest::kCorrespond:
      spec = fromProto(r.correspond());
      break;
    default:
      return runtime::invalidField("task", "set one of compute_operators, describe, deform, correspond");
  }
  if (!spec.ok()) return spec.status();
  if (!(r.timeout_seconds() >= 0) || r.timeout_seconds() > 86400 * 7) {
    return runtime::invalidField("timeout_seconds", "must be in [0, 604800]");
  }
  Submission s;
  s.spec = *std::move(spec);
  s.priority = r.priority();
  if (r.timeout_seconds() > 0) {
    s.deadline = pool::Clock::now() +
                 std::chrono::duration_cast<pool::Clock::duration>(std::chrono::duration<double>(r.timeout_seconds()));
  }
  return s;
}

absl::StatusOr<std::optional<pool::JobState>> fromProto(v1::JobState state) {
  switch (state) {
    case v1::JOB_STATE_UNSPECIFIED:
      return std::optional<pool::JobState>();
    case v1::JOB_STATE_QUEUED:
      return std::optional(pool::JobState::kQueued);
    case v1::JOB_STATE_RUNNING:
      return std::optional(pool::JobState::kRunning);
    case v1::JOB_STATE_SUCCEEDED:
      return std::optional(pool::JobState::kSucceeded);
    case v1::JOB_STATE_FAILED:
      return std::optional(pool::JobState::kFailed);
    case v1::JOB_STATE_CANCELLED:
      return std::optional(pool::JobState::kCancelled);
    case v1::JOB_STATE_EXPIRED:
      return std::optional(pool::JobState::kExpired);
    default:
      return runtime::invalidField("state", absl::StrCat("unknown job state ", int(state)));
  }
}

v1::ValidationReport toProto(const geometry::ValidationReport& r, const std::string& operator_problem) {
  v1::ValidationReport p;
  p.set_num_vertices(r.num_vertices);
  p.set_num_faces(r.num_faces);
  p.set_num_edges(r.num_edges);
  p.set_repeated_index_faces(r.repeated_index_faces);
  p.set_zero_area_faces(r.zero_area_faces);
  p.set_needle_faces(r.needle_faces);
  p.set_min_face_quality(r.min_face_quality);
  p.set_boundary_edges(r.boundary_edges);
  p.set_boundary_loops(r.boundary_loops);
  p.set_non_manifold_edges(r.non_manifold_edges);
  p.set_non_manifold_vertices(r.non_manifold_vertices);
  p.set_inconsistently_oriented_edges(r.inconsistently_oriented_edges);
  p.set_duplicate_faces(r.duplicate_faces);
  p.set_connected_components(r.connected_components);
  p.set_euler_characteristic(r.euler_characteristic);
  p.set_genus(r.genus);
  for (int i = 0; i < 3; ++i) {
    p.add_bounding_box_min(r.bounding_box.min[i]);
    p.add_bounding_box_max(r.bounding_box.max[i]);
  }
  p.set_total_area(r.total_area);
  p.set_operators_ok(operator_problem.empty());
  p.set_operator_problem(operator_problem);
  p.set_summary(r.summary());
  return p;
}

v1::Skin toProto(const geometry::VertexSkin& skin) {
  v1::Skin p;
  for (const std::string& name : skin.joint_names) p.add_joint_names(name);
  p.mutable_joints()->Add(skin.joints.begin(), skin.joints.end());
  p.mutable_weights()->Add(skin.weights.begin(), skin.weights.end());
  return p;
}

v1::MeshInfo toProto(const MeshRecord& r) {
  v1::MeshInfo m;
  m.set_mesh_id(r.id);
  m.set_name(r.name);
  const std::string& f = r.format;
  m.set_format(f == "obj"    ? v1::MESH_FORMAT_OBJ
               : f == "ply"  ? v1::MESH_FORMAT_PLY
               : f == "off"  ? v1::MESH_FORMAT_OFF
               : f == "stl"  ? v1::MESH_FORMAT_STL
               : f == "raw"  ? v1::MESH_FORMAT_RAW
               : f == "gltf" ? v1::MESH_FORMAT_GLTF
               : f == "glb"  ? v1::MESH_FORMAT_GLB
                             : v1::MESH_FORMAT_UNSPECIFIED);
  m.set_num_vertices(r.num_vertices);
  m.set_num_faces(r.num_faces);
  m.set_uploaded_bytes(r.uploaded_bytes);
  *m.mutable_report() = toProto(r.report, r.operator_problem);
  *m.mutable_created_at() = timestamp(r.created_at);
  m.set_vertices_welded(r.vertices_welded);
  m.set_polygons_triangulated(r.polygons_triangulated);
  m.set_vertices_unreferenced(r.vertices_unreferenced);
  return m;
}

v1::JobState toProto(pool::JobState s) {
  switch (s) {
    case pool::JobState::kQueued:
      return v1::JOB_STATE_QUEUED;
    case pool::JobState::kRunning:
      return v1::JOB_STATE_RUNNING;
    case pool::JobState::kSucceeded:
      return v1::JOB_STATE_SUCCEEDED;
    case pool::JobState::kFailed:
      return v1::JOB_STATE_FAILED;
    case pool::JobState::kCancelled:
      return v1::JOB_STATE_CANCELLED;
    case pool::JobState::kExpired:
      return v1::JOB_STATE_EXPIRED;
  }
  return v1::JOB_STATE_UNSPECIFIED;
}

v1::TaskSummary toProto(const tasks::TaskResult& r, double queue_seconds) {
  v1::TaskSummary s;
  s.set_mesh_id(r.mesh_id);
  s.set_model(r.model);
  s.set_operators_cached(r.operators_cached);
  s.set_queue_seconds(queue_seconds);
  s.set_operator_seconds(r.operator_seconds);
  s.set_model_seconds(r.model_seconds);
  s.set_compute_seconds(r.compute_seconds);
  s.set_num_vertices(r.num_vertices);
  s.set_num_faces(r.num_faces);
  for (double e : r.eigenvalues) s.add_eigenvalues(e);
  for (const auto& [k, v] : r.scalars) (*s.mutable_scalars())[k] = v;
  for (const auto& a : r.arrays) s.add_arrays(a.name);
  for (const std::string& t : r.operator_tiers) s.add_operators(t);
  for (const std::string& t : r.operator_tiers_computed) s.add_operators_computed(t);
  return s;
}

v1::Job toProto(const pool::Job& job, int64_t queue_position) {
  const pool::JobSnapshot s = job.snapshot();
  v1::Job j;
  j.set_job_id(job.id());
  j.set_kind(tasks::taskKindName(job.spec()));
  j.set_state(toProto(s.state));
  j.mutable_progress()->set_stage(s.stage);
  j.mutable_progress()->set_fraction(s.fraction);
  if (s.state == pool::JobState::kQueued && queue_position >= 0)
    j.mutable_progress()->set_queue_position(int32_t(queue_position));
  j.set_priority(job.priority());
  *j.mutable_submitted_at() = timestamp(s.submitted_at);
  if (s.state != pool::JobState::kQueued && s.started_at.time_since_epoch().count() != 0) {
    *j.mutable_started_at() = timestamp(s.started_at);
  }
  if (pool::isTerminal(s.state)) *j.mutable_finished_at() = timestamp(s.finished_at);
  if (!s.status.ok()) {
    j.set_error_code(int(s.status.code()));
    j.set_error_message(std::string(s.status.message()));
  }
  if (s.result) *j.mutable_summary() = toProto(*s.result, s.queue_seconds);
  return j;
}

v1::ModelInfo toProto(const tasks::ServedModel& m, bool is_default) {
  v1::ModelInfo p;
  const nn::ModelConfig& c = m.model->config;
  p.set_name(m.card.name);
  p.set_version(m.card.version);
  p.set_task(tasks::toString(m.card.task));
  p.set_architecture(m.architecture());
  p.set_input(c.input == nn::InputFeatures::kXyz ? "xyz" : c.input == nn::InputFeatures::kHks ? "hks" : "custom");
  p.set_output_channels(int32_t(c.head == nn::HeadType::kNjf ? 3 : c.out_channels));
  p.set_pose_length(int32_t(m.poseLength()));
  p.set_eigenpairs(m.needsEigenpairs() ? tasks::OperatorRequest{}.eigenpairs : 0);
  for (geometry::OperatorTier t : m.operatorTiers()) p.add_operators(geometry::tierName(t));
  p.set_parameters(m.parameters);
  p.set_is_default(is_default);
  p.set_description(m.card.description);
  for (const auto& [k, v] : m.card.metrics) (*p.mutable_metrics())[k] = v;
  p.set_config(nn::modelConfigToJson(c));
  return p;
}

// Packed arrays are little-endian on the wire and copied from memory as they are, so the host must
// be little-endian too.
static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__, "packed result arrays assume a little-endian host");

std::vector<v1::ArrayChunk> toChunks(const tasks::TaskResult& result, v1::ArrayEncoding encoding,
                                     int64_t max_chunk_values) {
  const bool packed = encoding == v1::ARRAY_ENCODING_PACKED;
  std::vector<v1::ArrayChunk> out;
  for (const tasks::ResultArray& a : result.arrays) {
    const int64_t cols = std::max(1, a.columns);
    const int64_t rows_per_chunk = std::max<int64_t>(1, max_chunk_values / cols);
    for (int64_t row = 0; row < a.rows || (a.rows == 0 && row == 0); row += rows_per_chunk) {
      v1::ArrayChunk c;
      c.set_name(a.name);
      c.set_rows(a.rows);
      c.set_columns(int32_t(cols));
      c.set_row_offset(row);
      const int64_t n = std::min(rows_per_chunk, a.rows - row) * cols;
      c.set_element(a.indices.empty() ? v1::ARRAY_ELEMENT_FLOAT32 : v1::ARRAY_ELEMENT_INT64);
      if (!a.indices.empty()) {
        if (packed) {
          c.set_packed(reinterpret_cast<const char*>(a.indices.data() + row * cols), size_t(n) * sizeof(int64_t));
        } else {
          c.mutable_indices()->Add(a.indices.begin() + row * cols, a.indices.begin() + row * cols + n);
        }
      } else if (n > 0) {
        if (packed) {
          c.set_packed(reinterpret_cast<const char*>(a.values.data() + row * cols), size_t(n) * sizeof(float));
        } else {
          c.mutable_values()->Add(a.values.begin() + row * cols, a.values.begin() + row * cols + n);
        }
      }
      out.push_back(std::move(c));
      if (a.rows == 0) break;
    }
  }
  return out;
}

}  // namespace meshattn::server
