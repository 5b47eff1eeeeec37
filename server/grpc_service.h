// GrpcService: the meshattn.v1.MeshAttn handlers on gRPC's callback API.
//
// Handlers are thin: authenticate, parse the request (proto_conversion.h), call InferenceService,
// map the outcome (status_mapping.h) and record the request metrics. Task RPCs create a job and
// stream it with a write reactor that follows the job's changes (progress, then result chunks,
// then the summary); a client that cancels or whose deadline passes cancels its job, so a worker
// stops at its next check point.
#pragma once

#include <atomic>
#include <optional>

#include "meshattn/v1/meshattn.grpc.pb.h"
#include "server/bearer_auth.h"
#include "server/idle_streams.h"
#include "server/inference_service.h"
#include "server/service_metrics.h"

namespace meshattn::server {

// A call's deadline on the job queue's clock; none when the client set none.
std::optional<pool::Clock::time_point> deadlineOf(const grpc::CallbackServerContext* ctx);

class GrpcService final : public ::meshattn::v1::MeshAttn::CallbackService {
 public:
  // `auth` and `metrics` may be null (auth off, no metrics); all must outlive the service. Until
  // `attach` gives it the InferenceService (the models are loaded), every call is UNAVAILABLE.
  GrpcService(const BearerAuth* auth, ServiceMetrics* metrics);
  void attach(InferenceService* service) { service_.store(service); }

  using Ctx = grpc::CallbackServerContext;
  grpc::ServerReadReactor<v1::UploadMeshRequest>* UploadMesh(Ctx* ctx, v1::UploadMeshResponse* response) override;
  grpc::ServerUnaryReactor* GetMesh(Ctx* ctx, const v1::GetMeshRequest* request, v1::MeshInfo* response) override;
  grpc::ServerUnaryReactor* ListMeshes(Ctx* ctx, const v1::ListMeshesRequest* request,
                                       v1::ListMeshesResponse* response) override;
  grpc::ServerUnaryReactor* DeleteMesh(Ctx* ctx, const v1::DeleteMeshRequest* request,
                                       v1::DeleteMeshResponse* response) override;
  grpc::ServerWriteReactor<v1::TaskEvent>* ComputeOperators(Ctx* ctx,
                                                            const v1::ComputeOperatorsRequest* request) override;
  grpc::ServerWriteReactor<v1::TaskEvent>* Describe(Ctx* ctx, const v1::DescribeRequest* request) override;
  grpc::ServerWriteReactor<v1::TaskEvent>* Deform(Ctx* ctx, const v1::DeformRequest* request) override;
  grpc::ServerWriteReactor<v1::TaskEvent>* Correspond(Ctx* ctx, const v1::CorrespondRequest* request) override;
  grpc::ServerUnaryReactor* SubmitJob(Ctx* ctx, const v1::SubmitJobRequest* request, v1::Job* response) override;
  grpc::ServerUnaryReactor* GetJob(Ctx* ctx, const v1::GetJobRequest* request, v1::Job* response) override;
  grpc::ServerWriteReactor<v1::TaskEvent>* WatchJob(Ctx* ctx, const v1::WatchJobRequest* request) override;
  grpc::ServerUnaryReactor* CancelJob(Ctx* ctx, const v1::CancelJobRequest* request, v1::Job* response) override;
  grpc::ServerUnaryReactor* ListJobs(Ctx* ctx, const v1::ListJobsRequest* request,
                                     v1::ListJobsResponse* response) override;
  grpc::ServerUnaryReactor* ListModels(Ctx* ctx, const v1::ListModelsRequest* request,
                                       v1::ListModelsResponse* response) override;
  grpc::ServerUnaryReactor* GetModel(Ctx* ctx, const v1::GetModelRequest* request, v1::ModelInfo* response) override;

  // Records one finished RPC (used by the reactors).
  void record(const char* method, const grpc::Status& status, std::chrono::steady_clock::time_point start);
  // Authentication, then readiness (UNAVAILABLE with a retry delay while the models load).
  absl::Status admit(Ctx* ctx) const;
  // Only after admit() succeeded.
  InferenceService& service() { return *service_.load(); }
  // Models loaded and not draining (no authentication: what a readiness probe asks).
  bool ready() const {
    InferenceService* s = service_.load();
    return s != nullptr && !s->draining();
  }
  // Upload streams watched for idleness.
  IdleStreams& idleUploads() { return idle_uploads_; }

 private:
  template <typename Body>
  grpc::ServerUnaryReactor* unary(Ctx* ctx, const char* method, Body&& body);
  // Submits the task and streams its job; result arrays in `encoding`.
  grpc::ServerWriteReactor<v1::TaskEvent>* task(Ctx* ctx, const char* method, absl::StatusOr<tasks::TaskSpec> spec,
                                                v1::ArrayEncoding encoding);

  std::atomic<InferenceService*> service_{nullptr};
  const BearerAuth* auth_;
  ServiceMetrics* metrics_;
  IdleStreams idle_uploads_;
};

}  // namespace meshattn::server
