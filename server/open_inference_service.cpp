#include "server/open_inference_service.h"

#include <atomic>
#include <cstring>
#include <limits>
#include <mutex>
#include <thread>

#include "absl/strings/str_cat.h"
#include "server/status_mapping.h"
#include "server/upload_order.h"
#include "worker/geometry/geometry_error.h"
#include "worker/runtime/status_details.h"

namespace meshattn::server {
namespace {

using Clock = std::chrono::steady_clock;
using InputTensor = inference::ModelInferRequest::InferInputTensor;

constexpr const char* kPlatform = "meshattn";
constexpr int64_t kMaxElements = int64_t{1} << 36;

// One input tensor: its metadata and either raw bytes or typed contents.
struct Input {
  const InputTensor* tensor = nullptr;
  const std::string* raw = nullptr;  // null: typed contents
  std::string field;                 // "inputs[k]"
};

absl::StatusOr<int64_t> elementCount(const Input& in) {
  int64_t n = 1;
  for (int64_t d : in.tensor->shape()) {
    if (d < 0 || d > kMaxElements || (d > 0 && n > kMaxElements / d)) {
      return runtime::invalidField(in.field,
                                   absl::StrCat("tensor '", in.tensor->name().substr(0, 40), "' has a bad shape"));
    }
    n *= d;
  }
  return n;
}

// The shape must be [N, 3] with N >= 1.
absl::StatusOr<int64_t> rowsOfTriples(const Input& in) {
  const auto& s = in.tensor->shape();
  if (s.size() != 2 || s[1] != 3 || s[0] < 1) {
    std::string shape;
    for (int64_t d : s) absl::StrAppend(&shape, shape.empty() ? "" : ", ", d);
    return runtime::invalidField(
        in.field, absl::StrCat("tensor '", in.tensor->name(), "' has shape [", shape, "]; expected [N, 3]"));
  }
  if (absl::StatusOr<int64_t> n = elementCount(in); !n.ok()) return n.status();
  return s[0];
}

// The values of a raw or typed tensor of `count` elements of type T (little-endian raw bytes).
template <typename T, typename Typed>
absl::StatusOr<std::vector<T>> valuesOf(const Input& in, int64_t count, const Typed& typed) {
  std::vector<T> out;
  if (in.raw) {
    if (int64_t(in.raw->size()) != count * int64_t(sizeof(T))) {
      return runtime::invalidField(in.field,
                                   absl::StrCat("tensor '", in.tensor->name(), "' has ", in.raw->size(),
                                                " raw bytes; its shape and datatype need ", count * sizeof(T)));
    }
    out.resize(size_t(count));
    std::memcpy(out.data(), in.raw->data(), in.raw->size());
    return out;
  }
  if (int64_t(typed.size()) != count) {
    return runtime::invalidField(in.field, absl::StrCat("tensor '", in.tensor->name(), "' has ", typed.size(),
                                                        " values in its contents; its shape needs ", count));
  }
  out.assign(typed.begin(), typed.end());
  return out;
}

absl::Status wrongType(const Input& in, const char* expected) {
  return runtime::invalidField(in.field, absl::StrCat("tensor '", in.tensor->name(), "' has datatype ",
                                                      in.tensor->datatype().substr(0, 20), "; expected ", expected));
}

void appendBytes(std::string& out, const void* data, size_t bytes) {
  out.append(static_cast<const char*>(data), bytes);
}

inference::InferParameter stringParameter(const std::string& value) {
  inference::InferParameter p;
  p.set_string_param(value);
  return p;
}

}  // namespace

std::string outputTensorName(const tasks::ServedModel& model) {
  switch (model.card.task) {
    case tasks::ModelTask::kSignals:
      return "signals";
    case tasks::ModelTask::kHks:
      return "hks";
    case tasks::ModelTask::kDeform:
      return "positions";
  }
  return "?";
}

namespace {

// The request's inputs by name (vertices, faces and, for a deform model, pose), each once, and
// its outputs checked against the model's one output.
struct NamedInputs {
  std::optional<Input> vertices, faces, pose;
};
absl::StatusOr<NamedInputs> namedInputs(const inference::ModelInferRequest& r, const InferCall& call, bool deform) {
  NamedInputs named;
  std::optional<Input>&vertices = named.vertices, &faces = named.faces, &pose = named.pose;
  const bool raw = r.raw_input_contents_size() > 0;
  if (raw && r.raw_input_contents_size() != r.inputs_size()) {
    return runtime::invalidField("raw_input_contents", absl::StrCat(r.raw_input_contents_size(), " raw contents for ",
                                                                    r.inputs_size(), " inputs; one per input"));
  }
  for (int k = 0; k < r.inputs_size(); ++k) {
    Input in{&r.inputs(k), raw ? &r.raw_input_contents(k) : nullptr, absl::StrCat("inputs[", k, "]")};
    if (raw && in.tensor->has_contents()) {
      return runtime::invalidField(in.field, "a tensor has typed contents although the request sends raw contents");
    }
    const std::string& name = in.tensor->name();
    std::optional<Input>* slot = name == "vertices"         ? &vertices
                                 : name == "faces"          ? &faces
                                 : name == "pose" && deform ? &pose
                                                            : nullptr;
    if (!slot) {
      return runtime::invalidField(
          in.field, absl::StrCat("model '", call.model->card.name, "' has no input '", name.substr(0, 40),
                                 "' (it takes vertices, faces", deform ? ", pose)" : ")"));
    }
    if (slot->has_value()) return runtime::invalidField(in.field, absl::StrCat("input '", name, "' is given twice"));
    *slot = in;
  }
  if (!vertices) return runtime::invalidField("inputs", "the input 'vertices' (FP32 [V, 3]) is missing");
  if (!faces) return runtime::invalidField("inputs", "the input 'faces' (INT32 [F, 3]) is missing");
  if (deform && !pose) {
    return runtime::invalidField("inputs",
                                 absl::StrCat("the input 'pose' (FP32 [", call.model->poseLength(), "]) is missing"));
  }
  for (const auto& o : r.outputs()) {
    if (o.name() != call.output) {
      return runtime::invalidField("outputs", absl::StrCat("model '", call.model->card.name, "' has no output '",
                                                           o.name().substr(0, 40), "' (it has ", call.output, ")"));
    }
  }

  return named;
}

// Vertices as float64 (the bytes of a RAW upload), from FP32 or FP64.
absl::Status appendVertexBytes(const Input& vertices, int64_t nv, std::string& out) {
  const std::string& vtype = vertices.tensor->datatype();
  if (vtype == "FP32") {
    absl::StatusOr<std::vector<float>> v =
        valuesOf<float>(vertices, nv * 3, vertices.tensor->contents().fp32_contents());
    if (!v.ok()) return v.status();
    for (float x : *v) {
      const double d = x;
      appendBytes(out, &d, sizeof d);
    }
  } else if (vtype == "FP64") {
    absl::StatusOr<std::vector<double>> v =
        valuesOf<double>(vertices, nv * 3, vertices.tensor->contents().fp64_contents());
    if (!v.ok()) return v.status();
    appendBytes(out, v->data(), v->size() * sizeof(double));
  } else {
    return wrongType(vertices, "FP32 (or FP64)");
  }
  return absl::OkStatus();
}

// Faces as int32 corners, from INT32 or INT64, each checked against the vertex count (the error
// names the tensor).
absl::Status appendFaceBytes(const Input& faces, int64_t nf, int64_t nv, std::string& out) {
  auto appendFaces = [&](const auto& f) -> absl::Status {
    for (size_t k = 0; k < f.size(); ++k) {
      const int64_t i = f[k];
      if (i < 0 || i >= nv) {
        return runtime::invalidField(
            faces.field, absl::StrCat("face ", k / 3, " references vertex ", i, " but the mesh has ", nv, " vertices"));
      }
      const int32_t narrow = int32_t(i);
      appendBytes(out, &narrow, sizeof narrow);
    }
    return absl::OkStatus();
  };
  const std::string& ftype = faces.tensor->datatype();
  if (ftype == "INT32") {
    absl::StatusOr<std::vector<int32_t>> f = valuesOf<int32_t>(faces, nf * 3, faces.tensor->contents().int_contents());
    if (!f.ok()) return f.status();
    if (absl::Status s = appendFaces(*f); !s.ok()) return s;
  } else if (ftype == "INT64") {
    absl::StatusOr<std::vector<int64_t>> f =
        valuesOf<int64_t>(faces, nf * 3, faces.tensor->contents().int64_contents());
    if (!f.ok()) return f.status();
    if (absl::Status s = appendFaces(*f); !s.ok()) return s;
  } else {
    return wrongType(faces, "INT32 (or INT64)");
  }
  return absl::OkStatus();
}

// A deform model's pose: FP32, as many values as the model takes.
absl::StatusOr<std::vector<float>> poseValues(const Input& pose, const tasks::ServedModel& model) {
  if (pose.tensor->datatype() != "FP32") return wrongType(pose, "FP32");
  absl::StatusOr<int64_t> n = elementCount(pose);
  if (!n.ok()) return n.status();
  if (*n != model.poseLength()) {
    return runtime::invalidField(pose.field, absl::StrCat("model '", model.card.name, "' takes ", model.poseLength(),
                                                          " pose values; 'pose' has ", *n));
  }
  absl::StatusOr<std::vector<float>> p = valuesOf<float>(pose, *n, pose.tensor->contents().fp32_contents());
  if (!p.ok()) return p.status();
  return *std::move(p);
}

}  // namespace

absl::StatusOr<InferCall> parseInferRequest(const inference::ModelInferRequest& r, const tasks::ModelRegistry& models) {
  InferCall call;
  absl::StatusOr<std::shared_ptr<const tasks::ServedModel>> model = models.find(r.model_name());
  if (!model.ok()) return runtime::withField(model.status(), "model_name");
  call.model = *model;
  if (!r.model_version().empty() && r.model_version() != call.model->card.version) {
    return runtime::withField(absl::NotFoundError(absl::StrCat("model '", r.model_name(), "' has no version '",
                                                               r.model_version().substr(0, 40), "' (it serves ",
                                                               call.model->card.version, ")")),
                              "model_version");
  }
  const bool deform = call.model->card.task == tasks::ModelTask::kDeform;
  call.output = outputTensorName(*call.model);

  absl::StatusOr<NamedInputs> named = namedInputs(r, call, deform);
  if (!named.ok()) return named.status();
  const Input &vertices = *named->vertices, &faces = *named->faces;

  // Vertices as float64, faces as int32: the bytes of a RAW upload.
  absl::StatusOr<int64_t> nv = rowsOfTriples(vertices);
  if (!nv.ok()) return nv.status();
  absl::StatusOr<int64_t> nf = rowsOfTriples(faces);
  if (!nf.ok()) return nf.status();
  call.raw_bytes.reserve(size_t(*nv * 24 + *nf * 12));
  if (absl::Status st = appendVertexBytes(vertices, *nv, call.raw_bytes); !st.ok()) return st;
  if (absl::Status st = appendFaceBytes(faces, *nf, *nv, call.raw_bytes); !st.ok()) return st;
  if (named->pose) {
    absl::StatusOr<std::vector<float>> p = poseValues(*named->pose, *call.model);
    if (!p.ok()) return p.status();
    call.pose = *std::move(p);
  }
  call.upload.format = UploadFormat::kRaw;
  call.upload.name = absl::StrCat("oip:", call.model->card.name);
  call.upload.total_bytes = int64_t(call.raw_bytes.size());
  call.upload.raw_vertex_count = *nv;
  call.upload.raw_face_count = *nf;
  return call;
}

tasks::TaskSpec inferTask(const InferCall& call, const tasks::MeshRef& mesh) {
  switch (call.model->card.task) {
    case tasks::ModelTask::kDeform: {
      tasks::DeformTask t;
      t.mesh = mesh;
      t.pose = call.pose;
      t.model = call.model->card.name;
      t.operators.eigenpairs_as_needed = true;
      return t;
    }
    case tasks::ModelTask::kHks:
    case tasks::ModelTask::kSignals:
      break;
  }
  tasks::DescribeTask t;
  t.mesh = mesh;
  t.kind = call.model->card.task == tasks::ModelTask::kHks ? tasks::DescriptorKind::kPredictedHks
                                                           : tasks::DescriptorKind::kCanonicalSignals;
  t.model = call.model->card.name;
  t.operators.eigenpairs_as_needed = true;
  return t;
}

absl::Status fillInferResponse(const InferCall& call, const tasks::TaskResult& result,
                               inference::ModelInferResponse* response) {
  for (const tasks::ResultArray& a : result.arrays) {
    if (a.name != call.output) continue;
    auto* out = response->add_outputs();
    out->set_name(a.name);
    out->add_shape(a.rows);
    out->add_shape(a.columns);
    std::string* bytes = response->add_raw_output_contents();
    if (!a.indices.empty()) {
      out->set_datatype("INT64");
      bytes->assign(reinterpret_cast<const char*>(a.indices.data()), a.indices.size() * sizeof(int64_t));
    } else {
      out->set_datatype("FP32");
      bytes->assign(reinterpret_cast<const char*>(a.values.data()), a.values.size() * sizeof(float));
    }
    return absl::OkStatus();
  }
  return absl::InternalError(absl::StrCat("the task returned no array '", call.output, "'"));
}

inference::ModelMetadataResponse modelMetadata(const tasks::ServedModel& model) {
  inference::ModelMetadataResponse m;
  m.set_name(model.card.name);
  m.add_versions(model.card.version);
  m.set_platform(kPlatform);
  auto tensor = [](auto* list, const std::string& name, const char* type, std::vector<int64_t> shape) {
    auto* t = list->Add();
    t->set_name(name);
    t->set_datatype(type);
    for (int64_t d : shape) t->add_shape(d);
  };
  tensor(m.mutable_inputs(), "vertices", "FP32", {-1, 3});
  tensor(m.mutable_inputs(), "faces", "INT32", {-1, 3});
  const bool deform = model.card.task == tasks::ModelTask::kDeform;
  if (deform) tensor(m.mutable_inputs(), "pose", "FP32", {model.poseLength()});
  const int64_t channels = deform ? 3 : model.model->config.out_channels;
  tensor(m.mutable_outputs(), outputTensorName(model), "FP32", {-1, channels});
  return m;
}

// ---------------------------------------------------------------------------------------------
// The service.

template <typename Body>
grpc::ServerUnaryReactor* OpenInferenceService::unary(Ctx* ctx, const char* method, bool need_service, Body&& body) {
  const Clock::time_point start = Clock::now();
  grpc::ServerUnaryReactor* reactor = ctx->DefaultReactor();
  absl::Status s = need_service ? front_.admit(ctx) : absl::OkStatus();
  if (s.ok()) s = body();
  const grpc::Status g = toGrpcStatus(s);
  front_.record(method, g, start);
  reactor->Finish(g);
  return reactor;
}

grpc::ServerUnaryReactor* OpenInferenceService::ServerLive(Ctx* ctx, const inference::ServerLiveRequest*,
                                                           inference::ServerLiveResponse* response) {
  return unary(ctx, "ServerLive", false, [&] {
    response->set_live(true);
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* OpenInferenceService::ServerReady(Ctx* ctx, const inference::ServerReadyRequest*,
                                                            inference::ServerReadyResponse* response) {
  return unary(ctx, "ServerReady", false, [&] {
    response->set_ready(front_.ready());  // models loaded, not draining (like /readyz, no token needed)
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* OpenInferenceService::ModelReady(Ctx* ctx, const inference::ModelReadyRequest* request,
                                                           inference::ModelReadyResponse* response) {
  return unary(ctx, "ModelReady", false, [&] {
    if (!front_.ready()) {
      response->set_ready(false);
      return absl::OkStatus();
    }
    absl::StatusOr<std::shared_ptr<const tasks::ServedModel>> m = front_.service().models().find(request->name());
    response->set_ready(m.ok() && (request->version().empty() || request->version() == (*m)->card.version));
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* OpenInferenceService::ServerMetadata(Ctx* ctx, const inference::ServerMetadataRequest*,
                                                               inference::ServerMetadataResponse* response) {
  return unary(ctx, "ServerMetadata", true, [&] {
    response->set_name("meshattn");
    response->set_version(MESHATTN_VERSION);
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* OpenInferenceService::ModelMetadata(Ctx* ctx, const inference::ModelMetadataRequest* request,
                                                              inference::ModelMetadataResponse* response) {
  return unary(ctx, "ModelMetadata", true, [&]() -> absl::Status {
    absl::StatusOr<std::shared_ptr<const tasks::ServedModel>> m = front_.service().models().find(request->name());
    if (!m.ok()) return runtime::withField(m.status(), "name");
    if (!request->version().empty() && request->version() != (*m)->card.version) {
      return runtime::withField(absl::NotFoundError(absl::StrCat("model '", request->name(), "' has no version '",
                                                                 request->version().substr(0, 40), "'")),
                                "version");
    }
    *response = modelMetadata(**m);
    return absl::OkStatus();
  });
}

namespace {

// ModelInfer: parse on the gRPC thread, store the mesh and submit on a thread of its own (a large
// mesh takes seconds to clean and validate; the upload budget bounds these threads), then answer
// when the job ends. A client that cancels cancels its job.
class InferReactor : public grpc::ServerUnaryReactor {
 public:
  InferReactor(OpenInferenceService& owner, grpc::CallbackServerContext* ctx,
               const inference::ModelInferRequest* request, inference::ModelInferResponse* response)
      : owner_(owner), ctx_(ctx), response_(response), link_(std::make_shared<Link>()) {
    link_->reactor = this;
    absl::Status s = owner_.front().admit(ctx);
    absl::StatusOr<InferCall> call =
        s.ok() ? parseInferRequest(*request, owner_.front().service().models()) : absl::StatusOr<InferCall>(s);
    if (!call.ok()) {
      finish(call.status());
      return;
    }
    call_ = *std::move(call);
    response_->set_model_name(call_.model->card.name);
    response_->set_model_version(call_.model->card.version);
    response_->set_id(request->id());
    absl::StatusOr<UploadSession> session = owner_.front().service().newUpload();
    if (!session.ok()) {
      finish(session.status());
      return;
    }
    session_.emplace(*std::move(session));
    refs_ = 2;  // OnDone and the thread both release
    std::thread([this] {
      start();
      release();
    }).detach();
  }

  void OnCancel() override {
    pool::JobPtr job;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      cancelled_ = true;
      job = job_;
    }
    if (job) (void)owner_.front().service().cancel(job->id());
  }

  void OnDone() override {
    {
      std::lock_guard<std::mutex> lock(link_->mutex);
      link_->reactor = nullptr;
    }
    release();
  }

 private:
  struct Link {
    std::mutex mutex;
    InferReactor* reactor = nullptr;
  };

  // The reactor lives until gRPC is done with it and its thread (if any) has returned.
  void release() {
    if (refs_.fetch_sub(1) != 1) return;
    if (job_ && token_) job_->unsubscribe(token_);
    delete this;
  }

  // On its own thread: nothing may escape it.
  void start() {
    absl::Status s;
    try {
      s = storeAndSubmit();
    } catch (...) {
      s = geometry::currentExceptionToStatus();
    }
    if (!s.ok()) finish(s);
  }

  absl::Status storeAndSubmit() {
    InferenceService& service = owner_.front().service();
    const int64_t chunk = service.uploadLimits().max_chunk_bytes;
    absl::Status s = session_->begin(call_.upload);
    for (size_t off = 0; s.ok() && off < call_.raw_bytes.size(); off += size_t(chunk)) {
      s = session_->append(std::string_view(call_.raw_bytes).substr(off, size_t(chunk)));
    }
    if (!s.ok()) return s;
    std::string().swap(call_.raw_bytes);
    absl::StatusOr<MeshStore::PutResult> put = service.finishUpload(*session_, [this]() -> absl::Status {
      if (ctx_->IsCancelled()) return absl::CancelledError("the request was cancelled");
      return absl::OkStatus();
    });
    session_.reset();
    if (!put.ok()) return put.status();
    (*response_->mutable_parameters())["mesh_id"] = stringParameter(put->record.id);
    (*response_->mutable_parameters())["upload_id"] = stringParameter(put->upload_id);
    // Rows in the order of the input vertices unless the stored mesh kept it.
    const std::vector<int64_t>& map = put->upload.vertex_map;
    bool identity = int64_t(map.size()) == put->record.num_vertices;
    for (size_t v = 0; identity && v < map.size(); ++v) identity = map[v] == int64_t(v);
    if (!identity) order_.rows = std::make_shared<const cache::UploadMap>(std::move(put->upload));

    Submission sub;
    sub.spec = inferTask(call_, tasks::MeshRef{put->record.id, nullptr, put->upload_id});
    sub.deadline = deadlineOf(ctx_);
    absl::StatusOr<pool::JobPtr> job = service.submit(std::move(sub));
    if (!job.ok()) return job.status();
    bool cancelled;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      job_ = *job;
      cancelled = cancelled_;
    }
    if (cancelled) (void)service.cancel(job_->id());
    token_ = job_->subscribe([link = link_] {
      std::lock_guard<std::mutex> lock(link->mutex);
      if (link->reactor) link->reactor->check();
    });
    check();
    return absl::OkStatus();
  }

  // Answers once the job has ended; called by the job's listener and by the submitting thread.
  void check() {
    std::lock_guard<std::mutex> lock(respond_mutex_);
    if (finished_) return;
    const pool::JobSnapshot s = job_->snapshot();
    if (!pool::isTerminal(s.state)) return;
    if (s.state != pool::JobState::kSucceeded) return finish(s.status);
    if (s.arrays_released)
      return finish(absl::InternalError("the result's arrays were released before they were sent"));
    absl::Status filled = order_.empty() ? fillInferResponse(call_, *s.result, response_)
                                         : fillInferResponse(call_, inUploadOrder(*s.result, order_), response_);
    finish(filled);
  }

  void finish(const absl::Status& s) {
    if (finished_.exchange(true)) return;
    const grpc::Status g = toGrpcStatus(s);
    owner_.front().record("ModelInfer", g, start_);
    Finish(g);
  }

  OpenInferenceService& owner_;
  grpc::CallbackServerContext* ctx_;
  inference::ModelInferResponse* response_;
  std::shared_ptr<Link> link_;
  InferCall call_;
  std::optional<UploadSession> session_;
  UploadOrder order_;
  std::mutex mutex_;  // cancelled_, job_
  bool cancelled_ = false;
  std::mutex respond_mutex_;  // one check() writes the response
  std::atomic<int> refs_{1};
  pool::JobPtr job_;
  uint64_t token_ = 0;
  std::atomic<bool> finished_{false};
  const Clock::time_point start_ = Clock::now();
};

}  // namespace

grpc::ServerUnaryReactor* OpenInferenceService::ModelInfer(Ctx* ctx, const inference::ModelInferRequest* request,
                                                           inference::ModelInferResponse* response) {
  return new InferReactor(*this, ctx, request, response);
}

}  // namespace meshattn::server
