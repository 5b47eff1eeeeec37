// Protobuf <-> the service's value types, parsed once at the edge.
//
// Requests become UploadSpec / Submission (INVALID_ARGUMENT with the field for a bad enum or a
// missing id); records, jobs and results become messages. Result arrays are cut into ArrayChunk
// messages of at most `max_chunk_values` values, so no message nears gRPC's 4 MiB default limit.
#pragma once

#include <vector>

#include "absl/status/statusor.h"
#include "meshattn/v1/meshattn.grpc.pb.h"
#include "server/inference_service.h"

namespace meshattn::tasks {
struct ServedModel;  // worker/tasks/model_registry.h
}  // namespace meshattn::tasks

namespace meshattn::server {

namespace v1 = ::meshattn::v1;

absl::StatusOr<UploadSpec> fromProto(const v1::UploadMetadata& m);

absl::StatusOr<tasks::OperatorRequest> fromProto(const v1::OperatorOptions& o);
absl::StatusOr<tasks::TaskSpec> fromProto(const v1::ComputeOperatorsRequest& r);
absl::StatusOr<tasks::TaskSpec> fromProto(const v1::DescribeRequest& r);
absl::StatusOr<tasks::TaskSpec> fromProto(const v1::DeformRequest& r);
absl::StatusOr<tasks::TaskSpec> fromProto(const v1::CorrespondRequest& r);
// The task of a SubmitJob, with its priority and timeout.
absl::StatusOr<Submission> fromProto(const v1::SubmitJobRequest& r);
absl::StatusOr<std::optional<pool::JobState>> fromProto(v1::JobState state);

v1::MeshInfo toProto(const MeshRecord& record);
v1::Skin toProto(const geometry::VertexSkin& skin);
v1::ValidationReport toProto(const geometry::ValidationReport& report, const std::string& operator_problem);
v1::JobState toProto(pool::JobState state);
v1::Job toProto(const pool::Job& job, int64_t queue_position);
v1::TaskSummary toProto(const tasks::TaskResult& result, double queue_seconds);
v1::ModelInfo toProto(const tasks::ServedModel& model, bool is_default);

// The chunks of one result's arrays, in order.
inline constexpr int64_t kMaxChunkValues = 131072;  // 512 KiB of float32, 1 MiB of int64
std::vector<v1::ArrayChunk> toChunks(const tasks::TaskResult& result,
                                     v1::ArrayEncoding encoding = v1::ARRAY_ENCODING_REPEATED,
                                     int64_t max_chunk_values = kMaxChunkValues);

}  // namespace meshattn::server
