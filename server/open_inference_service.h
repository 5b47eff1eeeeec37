// OpenInferenceService: the Open Inference Protocol (KServe v2, inference.GRPCInferenceService)
// beside meshattn.v1 on the same port, so the clients, load tools and gateways of that protocol
// reach meshattn's models.
//
// Every loaded model is an OIP model of its name and card version, platform "meshattn":
//   inputs   vertices  FP32 [V, 3]   (FP64 accepted)
//            faces     INT32 [F, 3]  (INT64 accepted), 0-based triangle corners
//            pose      FP32 [J * 3]  deform models only (the model's pose length)
//   outputs  signals   FP32 [V, C]   signals models (canonical signals)
//            hks       FP32 [V, C]   hks models (predicted HKS)
//            positions FP32 [V, 3]   deform models
// Inputs arrive as raw_input_contents or typed contents; outputs leave as raw_output_contents,
// rows in the order of the input vertices (a vertex no face uses gets NaN). The mesh goes through
// the same limits and budgets as a RAW upload and is stored like one (content addressed, so
// repeated requests on one mesh reuse its cached operators); the response's "mesh_id" and
// "upload_id" parameters name it for meshattn.v1 (DeleteMesh removes it). Errors are the same
// statuses as meshattn.v1's, with the offending tensor named in the BadRequest field. The
// liveness and readiness calls (ServerLive, ServerReady, ModelReady) need no token, like the
// metrics port's probes; every other call is authenticated as meshattn.v1's are.
//
// The translation (parseInferRequest, fillInferResponse, modelMetadata) is plain functions, tested
// without gRPC; the service is a thin layer of handlers over them and InferenceService.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "inference/grpc_predict_v2.grpc.pb.h"
#include "server/grpc_service.h"
#include "server/upload_session.h"
#include "worker/tasks/model_registry.h"
#include "worker/tasks/task.h"

namespace meshattn::server {

// A ModelInfer request as the service runs it.
struct InferCall {
  std::shared_ptr<const tasks::ServedModel> model;
  UploadSpec upload;        // RAW, with the vertex and face counts
  std::string raw_bytes;    // #V*3 float64 positions, then #F*3 int32 indices (a RAW upload's bytes)
  std::vector<float> pose;  // deform models
  std::string output;       // the model's one output tensor ("signals", "hks", "positions")
};

// The output tensor a model's task produces.
std::string outputTensorName(const tasks::ServedModel& model);
// INVALID_ARGUMENT (field "inputs", "inputs[k]", "outputs", "model_version") or NOT_FOUND
// (field "model_name") naming what is wrong.
absl::StatusOr<InferCall> parseInferRequest(const inference::ModelInferRequest& request,
                                            const tasks::ModelRegistry& models);
// The task of a parsed call on the stored mesh `mesh` (with the upload id of its maps).
tasks::TaskSpec inferTask(const InferCall& call, const tasks::MeshRef& mesh);
// Fills outputs and raw_output_contents from a result already in the caller's vertex order.
absl::Status fillInferResponse(const InferCall& call, const tasks::TaskResult& result,
                               inference::ModelInferResponse* response);
inference::ModelMetadataResponse modelMetadata(const tasks::ServedModel& model);

class OpenInferenceService final : public ::inference::GRPCInferenceService::CallbackService {
 public:
  // Authentication, readiness, metrics and the InferenceService come from `front` (the
  // meshattn.v1 service of the same server), which must outlive this one.
  explicit OpenInferenceService(GrpcService& front) : front_(front) {}

  using Ctx = grpc::CallbackServerContext;
  grpc::ServerUnaryReactor* ServerLive(Ctx* ctx, const inference::ServerLiveRequest* request,
                                       inference::ServerLiveResponse* response) override;
  grpc::ServerUnaryReactor* ServerReady(Ctx* ctx, const inference::ServerReadyRequest* request,
                                        inference::ServerReadyResponse* response) override;
  grpc::ServerUnaryReactor* ModelReady(Ctx* ctx, const inference::ModelReadyRequest* request,
                                       inference::ModelReadyResponse* response) override;
  grpc::ServerUnaryReactor* ServerMetadata(Ctx* ctx, const inference::ServerMetadataRequest* request,
                                           inference::ServerMetadataResponse* response) override;
  grpc::ServerUnaryReactor* ModelMetadata(Ctx* ctx, const inference::ModelMetadataRequest* request,
                                          inference::ModelMetadataResponse* response) override;
  grpc::ServerUnaryReactor* ModelInfer(Ctx* ctx, const inference::ModelInferRequest* request,
                                       inference::ModelInferResponse* response) override;

  GrpcService& front() { return front_; }

 private:
  template <typename Body>
  grpc::ServerUnaryReactor* unary(Ctx* ctx, const char* method, bool need_service, Body&& body);

  GrpcService& front_;
};

}  // namespace meshattn::server
