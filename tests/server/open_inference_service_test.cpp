// The Open Inference Protocol (server/open_inference_service.h) end to end on a loopback port,
// with a stub generated from the standard inference.GRPCInferenceService proto: health and
// metadata, ModelInfer with raw and typed contents equal to the same task over meshattn.v1, the
// caller's vertex order, and bad requests naming the offending tensor.
#include <grpcpp/create_channel.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>

#include "google/rpc/status.pb.h"
#include "inference/grpc_predict_v2.grpc.pb.h"
#include "tests/service_fixture.h"
#include "tests/test_meshes.h"

namespace meshattn {
namespace {

using testing::RunningServer;
namespace v1 = ::meshattn::v1;

// The torus as float32 positions and int32 faces, the tensors an OIP client sends.
struct Tensors {
  std::vector<float> vertices;
  std::vector<int32_t> faces;
};

Tensors torusTensors() {
  const geometry::SurfaceMesh& m = testing::testMeshes()[0].mesh;
  Tensors t;
  for (Eigen::Index v = 0; v < m.V.rows(); ++v)
    for (int c = 0; c < 3; ++c) t.vertices.push_back(float(m.V(v, c)));
  for (Eigen::Index f = 0; f < m.F.rows(); ++f)
    for (int c = 0; c < 3; ++c) t.faces.push_back(m.F(f, c));
  return t;
}

template <typename T>
std::string bytesOf(const std::vector<T>& v) {
  return std::string(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(T));
}

void addInput(inference::ModelInferRequest& r, const std::string& name, const std::string& type,
              std::vector<int64_t> shape) {
  auto* in = r.add_inputs();
  in->set_name(name);
  in->set_datatype(type);
  for (int64_t d : shape) in->add_shape(d);
}

inference::ModelInferRequest rawRequest(const std::string& model, const Tensors& t) {
  inference::ModelInferRequest r;
  r.set_model_name(model);
  r.set_id("request-7");
  addInput(r, "vertices", "FP32", {int64_t(t.vertices.size() / 3), 3});
  addInput(r, "faces", "INT32", {int64_t(t.faces.size() / 3), 3});
  r.add_raw_input_contents(bytesOf(t.vertices));
  r.add_raw_input_contents(bytesOf(t.faces));
  return r;
}

std::vector<float> floatsOf(const std::string& raw) {
  std::vector<float> v(raw.size() / 4);
  std::memcpy(v.data(), raw.data(), raw.size());
  return v;
}

// The BadRequest field of a failed call ("" when none).
std::string fieldOf(const grpc::Status& s) {
  google::rpc::Status status;
  if (!status.ParseFromString(s.error_details())) return "";
  for (const auto& d : status.details()) {
    google::rpc::BadRequest bad;
    if (d.UnpackTo(&bad) && bad.field_violations_size() > 0) return bad.field_violations(0).field();
  }
  return "";
}

class OpenInference : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new std::string(testing::scratchDirectory("oip"));
    testing::writeTestModels(*dir_ + "/models");
    server_ = new RunningServer(testing::startServer(testing::testConfig(*dir_)));
    stub_ = inference::GRPCInferenceService::NewStub(
                grpc::CreateChannel(server_->target, grpc::InsecureChannelCredentials()))
                .release();
  }
  static void TearDownTestSuite() {
    delete stub_;
    delete server_;
    delete dir_;
  }

  grpc::Status infer(const inference::ModelInferRequest& r, inference::ModelInferResponse* out) {
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
    return stub_->ModelInfer(&ctx, r, out);
  }
  // The same mesh over meshattn.v1, and its predicted HKS there.
  std::vector<float> v1Hks(const Tensors& t, std::string* mesh_id) {
    std::vector<double> pos(t.vertices.begin(), t.vertices.end());
    absl::StatusOr<v1::UploadMeshResponse> up = server_->client->uploadArrays(pos, t.faces, "v1");
    EXPECT_TRUE(up.ok()) << up.status();
    *mesh_id = up->mesh().mesh_id();
    v1::DescribeRequest d;
    d.set_mesh_id(*mesh_id);
    d.set_kind(v1::DESCRIPTOR_KIND_PREDICTED_HKS);
    d.set_model(testing::kHksModel);
    absl::StatusOr<client::TaskOutput> out = server_->client->describe(d);
    EXPECT_TRUE(out.ok()) << out.status();
    return out->arrays.at("hks").values;
  }

  static std::string* dir_;
  static RunningServer* server_;
  static inference::GRPCInferenceService::Stub* stub_;
};
std::string* OpenInference::dir_ = nullptr;
RunningServer* OpenInference::server_ = nullptr;
inference::GRPCInferenceService::Stub* OpenInference::stub_ = nullptr;

TEST_F(OpenInference, HealthAndMetadata) {
  {
    grpc::ClientContext ctx;
    inference::ServerLiveResponse r;
    ASSERT_TRUE(stub_->ServerLive(&ctx, {}, &r).ok());
    EXPECT_TRUE(r.live());
  }
  {
    grpc::ClientContext ctx;
    inference::ServerReadyResponse r;
    ASSERT_TRUE(stub_->ServerReady(&ctx, {}, &r).ok());
    EXPECT_TRUE(r.ready());
  }
  {
    grpc::ClientContext ctx;
    inference::ServerMetadataResponse r;
    ASSERT_TRUE(stub_->ServerMetadata(&ctx, {}, &r).ok());
    EXPECT_EQ(r.name(), "meshattn");
    EXPECT_FALSE(r.version().empty());
  }
  for (const auto& [name, version, ready] :
       {std::tuple{testing::kSignalsModel, "", true}, std::tuple{testing::kDeformModel, "1", true},
        std::tuple{testing::kDeformModel, "99", false}, std::tuple{"no-such-model", "", false}}) {
    grpc::ClientContext ctx;
    inference::ModelReadyRequest q;
    q.set_name(name);
    q.set_version(version);
    inference::ModelReadyResponse r;
    ASSERT_TRUE(stub_->ModelReady(&ctx, q, &r).ok());
    EXPECT_EQ(r.ready(), ready) << name << "@" << version;
  }
  {
    grpc::ClientContext ctx;
    inference::ModelMetadataRequest q;
    q.set_name(testing::kDeformModel);
    inference::ModelMetadataResponse r;
    ASSERT_TRUE(stub_->ModelMetadata(&ctx, q, &r).ok());
    EXPECT_EQ(r.platform(), "meshattn");
    ASSERT_EQ(r.inputs_size(), 3);
    EXPECT_EQ(r.inputs(0).name(), "vertices");
    EXPECT_EQ(r.inputs(1).datatype(), "INT32");
    EXPECT_EQ(r.inputs(2).name(), "pose");
    EXPECT_EQ(r.inputs(2).shape(0), testing::kDeformPoseLength);
    ASSERT_EQ(r.outputs_size(), 1);
    EXPECT_EQ(r.outputs(0).name(), "positions");
    EXPECT_EQ(r.outputs(0).shape(1), 3);
  }
  {
    grpc::ClientContext ctx;
    inference::ModelMetadataRequest q;
    q.set_name("no-such-model");
    inference::ModelMetadataResponse r;
    const grpc::Status s = stub_->ModelMetadata(&ctx, q, &r);
    EXPECT_EQ(s.error_code(), grpc::NOT_FOUND);
    EXPECT_EQ(fieldOf(s), "name");
  }
}

TEST_F(OpenInference, ModelInferEqualsTheSameTaskOverMeshattnV1) {
  const Tensors t = torusTensors();
  std::string mesh_id;
  const std::vector<float> expected = v1Hks(t, &mesh_id);

  inference::ModelInferResponse raw;
  ASSERT_TRUE(infer(rawRequest(testing::kHksModel, t), &raw).ok());
  EXPECT_EQ(raw.model_name(), testing::kHksModel);
  EXPECT_EQ(raw.id(), "request-7");
  EXPECT_EQ(raw.parameters().at("mesh_id").string_param(), mesh_id);  // the same stored mesh
  ASSERT_EQ(raw.outputs_size(), 1);
  EXPECT_EQ(raw.outputs(0).name(), "hks");
  EXPECT_EQ(raw.outputs(0).datatype(), "FP32");
  EXPECT_EQ(raw.outputs(0).shape(0), int64_t(t.vertices.size() / 3));
  EXPECT_EQ(raw.outputs(0).shape(1), 16);
  EXPECT_EQ(floatsOf(raw.raw_output_contents(0)), expected);

  // Typed contents, FP64 vertices and INT64 faces: the same answer.
  inference::ModelInferRequest typed;
  typed.set_model_name(testing::kHksModel);
  addInput(typed, "vertices", "FP64", {int64_t(t.vertices.size() / 3), 3});
  addInput(typed, "faces", "INT64", {int64_t(t.faces.size() / 3), 3});
  for (float x : t.vertices) typed.mutable_inputs(0)->mutable_contents()->add_fp64_contents(x);
  for (int32_t i : t.faces) typed.mutable_inputs(1)->mutable_contents()->add_int64_contents(i);
  typed.add_outputs()->set_name("hks");
  inference::ModelInferResponse out;
  ASSERT_TRUE(infer(typed, &out).ok());
  EXPECT_EQ(floatsOf(out.raw_output_contents(0)), expected);
}

TEST_F(OpenInference, DeformRowsFollowTheInputVertices) {
  Tensors t = torusTensors();
  const int64_t nv = int64_t(t.vertices.size() / 3);
  t.vertices.insert(t.vertices.end(), {7.f, 7.f, 7.f});  // a vertex no face uses
  inference::ModelInferRequest r = rawRequest(testing::kDeformModel, t);
  addInput(r, "pose", "FP32", {testing::kDeformPoseLength});
  r.add_raw_input_contents(bytesOf(std::vector<float>(testing::kDeformPoseLength, 0.1f)));
  inference::ModelInferResponse out;
  const grpc::Status s = infer(r, &out);
  ASSERT_TRUE(s.ok()) << s.error_message();
  ASSERT_EQ(out.outputs(0).name(), "positions");
  EXPECT_EQ(out.outputs(0).shape(0), nv + 1);
  const std::vector<float> p = floatsOf(out.raw_output_contents(0));
  ASSERT_EQ(int64_t(p.size()), 3 * (nv + 1));
  for (int c = 0; c < 3; ++c) EXPECT_TRUE(std::isnan(p[3 * nv + c]));
  for (int64_t k = 0; k < 3 * nv; ++k) ASSERT_TRUE(std::isfinite(p[k])) << k;
}

TEST_F(OpenInference, BadRequestsNameTheTensor) {
  const Tensors t = torusTensors();
  struct Case {
    const char* what;
    std::function<void(inference::ModelInferRequest&)> change;
    grpc::StatusCode code;
    std::string field;
  };
  const std::vector<Case> cases = {
      {"unknown model", [](auto& r) { r.set_model_name("nope"); }, grpc::NOT_FOUND, "model_name"},
      {"unknown version", [](auto& r) { r.set_model_version("42"); }, grpc::NOT_FOUND, "model_version"},
      {"no faces",
       [](auto& r) {
         r.mutable_inputs()->RemoveLast();
         r.mutable_raw_input_contents()->RemoveLast();
       },
       grpc::INVALID_ARGUMENT, "inputs"},
      {"raw count", [](auto& r) { r.mutable_raw_input_contents()->RemoveLast(); }, grpc::INVALID_ARGUMENT,
       "raw_input_contents"},
      {"short raw", [](auto& r) { r.mutable_raw_input_contents(0)->resize(12); }, grpc::INVALID_ARGUMENT, "inputs[0]"},
      {"shape", [](auto& r) { r.mutable_inputs(0)->set_shape(1, 2); }, grpc::INVALID_ARGUMENT, "inputs[0]"},
      {"datatype", [](auto& r) { r.mutable_inputs(1)->set_datatype("FP16"); }, grpc::INVALID_ARGUMENT, "inputs[1]"},
      {"unknown input", [](auto& r) { r.mutable_inputs(1)->set_name("triangles"); }, grpc::INVALID_ARGUMENT,
       "inputs[1]"},
      {"pose to a non-deform model",
       [](auto& r) {
         addInput(r, "pose", "FP32", {6});
         r.add_raw_input_contents(std::string(24, '\0'));
       },
       grpc::INVALID_ARGUMENT, "inputs[2]"},
      {"unknown output", [](auto& r) { r.add_outputs()->set_name("features"); }, grpc::INVALID_ARGUMENT, "outputs"},
      {"index out of range",
       [](auto& r) {
         int32_t big = 1 << 20;
         std::memcpy(r.mutable_raw_input_contents(1)->data(), &big, 4);
       },
       grpc::INVALID_ARGUMENT, "inputs[1]"},
  };
  for (const Case& c : cases) {
    inference::ModelInferRequest r = rawRequest(testing::kHksModel, t);
    c.change(r);
    inference::ModelInferResponse out;
    const grpc::Status s = infer(r, &out);
    EXPECT_EQ(s.error_code(), c.code) << c.what << ": " << s.error_message();
    EXPECT_FALSE(s.error_message().empty()) << c.what;
    EXPECT_EQ(fieldOf(s), c.field) << c.what << ": " << s.error_message();
  }
  // The server is fine afterwards.
  inference::ModelInferResponse ok;
  EXPECT_TRUE(infer(rawRequest(testing::kHksModel, t), &ok).ok());
}

}  // namespace
}  // namespace meshattn
