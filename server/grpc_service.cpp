#include "server/grpc_service.h"

#include <memory>
#include <mutex>
#include <thread>

#include "absl/strings/str_cat.h"
#include "server/proto_conversion.h"
#include "server/status_mapping.h"
#include "worker/geometry/geometry_error.h"
#include "worker/runtime/status_details.h"
#include "worker/tasks/model_registry.h"

namespace meshattn::server {

namespace {

using Clock = std::chrono::steady_clock;

// The client's deadline (if any) as a steady-clock time point.

// Runs `body` (returning a StatusOr) with every exception turned into a status.
template <typename Body>
auto guarded(Body&& body) -> decltype(body()) {
  try {
    return body();
  } catch (...) {
    return geometry::currentExceptionToStatus();
  }
}

// A finished-at-once write reactor (an error before any job exists).
class FailedStream : public grpc::ServerWriteReactor<v1::TaskEvent> {
 public:
  explicit FailedStream(const grpc::Status& status) { Finish(status); }
  void OnDone() override { delete this; }
};

// UploadMesh: metadata, then chunks; parsing runs off the gRPC thread once the client half-closes.
// The upload holds a ticket of the process's UploadBudget from its first message to its end, and
// is watched for idleness: one that sends nothing for the idle timeout is cancelled.
class UploadReactor : public grpc::ServerReadReactor<v1::UploadMeshRequest> {
 public:
  UploadReactor(GrpcService& owner, grpc::CallbackServerContext* ctx, v1::UploadMeshResponse* response)
      : owner_(owner), ctx_(ctx), response_(response) {
    if (absl::Status s = owner_.admit(ctx); !s.ok()) {
      finish(s);
      return;
    }
    absl::StatusOr<UploadSession> session = owner_.service().newUpload();
    if (!session.ok()) {
      finish(session.status());
      return;
    }
    session_.emplace(*std::move(session));
    owner_.idleUploads().watch(this, ctx_, owner_.service().uploadLimits().idle_timeout_seconds);
    StartRead(&request_);
  }

  void OnReadDone(bool ok) override {
    owner_.idleUploads().touch(this);
    if (!ok) {
      if (ctx_->IsCancelled()) return finish(absl::CancelledError("the upload was cancelled or idle too long"));
      // Half-close: the upload is complete. Parsing a large mesh takes seconds: not on a gRPC thread.
      // The thread is bounded by the upload budget (one per open upload).
      owner_.idleUploads().forget(this);
      std::thread([this] { complete(); }).detach();
      return;
    }
    absl::Status s;
    if (!begun_) {
      if (request_.part_case() != v1::UploadMeshRequest::kMetadata) {
        s = runtime::invalidField("metadata", "the first message of an upload must be its metadata, not a chunk");
      } else {
        absl::StatusOr<UploadSpec> spec = fromProto(request_.metadata());
        s = spec.ok() ? session_->begin(*spec) : spec.status();
        begun_ = true;
      }
    } else if (request_.part_case() != v1::UploadMeshRequest::kChunk) {
      s = runtime::invalidField("metadata", "metadata may only be sent once, in the first message");
    } else {
      s = session_->append(request_.chunk());
    }
    if (!s.ok()) return finish(s);
    StartRead(&request_);
  }

  void OnDone() override { delete this; }

 private:
  // Runs on its own thread: nothing may escape it (an exception would end the process).
  void complete() {
    absl::StatusOr<MeshStore::PutResult> put = guarded([&] {
      return owner_.service().finishUpload(*session_, [this]() -> absl::Status {
        if (ctx_->IsCancelled()) return absl::CancelledError("the upload was cancelled while parsing");
        if (std::chrono::system_clock::now() > ctx_->deadline()) {
          return absl::DeadlineExceededError("the upload's deadline passed while parsing");
        }
        return absl::OkStatus();
      });
    });
    session_.reset();  // releases the buffered bytes and the budget ticket before answering
    if (!put.ok()) return finish(put.status());
    *response_->mutable_mesh() = toProto(put->record);
    response_->set_created(put->created);
    response_->set_upload_id(put->upload_id);
    response_->mutable_vertex_map()->Add(put->upload.vertex_map.begin(), put->upload.vertex_map.end());
    response_->mutable_face_map()->Add(put->upload.face_map.begin(), put->upload.face_map.end());
    response_->mutable_triangle_faces()->Add(put->upload.triangle_face.begin(), put->upload.triangle_face.end());
    if (!put->upload.skin.empty()) *response_->mutable_skin() = toProto(put->upload.skin);
    finish(absl::OkStatus());
  }

  void finish(const absl::Status& s) {
    owner_.idleUploads().forget(this);
    session_.reset();  // the budget ticket is back before the client sees the status
    const grpc::Status g = toGrpcStatus(s);
    owner_.record("UploadMesh", g, start_);
    Finish(g);
  }

  GrpcService& owner_;
  grpc::CallbackServerContext* ctx_;
  v1::UploadMeshResponse* response_;
  std::optional<UploadSession> session_;
  v1::UploadMeshRequest request_;
  bool begun_ = false;
  const Clock::time_point start_ = Clock::now();
};

// Streams a job: progress events while it is queued or running, then its result chunks and the
// summary, or its error status. At most one write is in flight; progress changes that happen
// meanwhile are coalesced into the next event.
class JobStream : public grpc::ServerWriteReactor<v1::TaskEvent> {
 public:
  JobStream(GrpcService& owner, const char* method, pool::JobPtr job, bool owns_job, v1::ArrayEncoding encoding)
      : owner_(owner),
        method_(method),
        job_(std::move(job)),
        owns_job_(owns_job),
        encoding_(encoding),
        link_(std::make_shared<Link>()) {
    link_->stream = this;
    token_ = job_->subscribe([link = link_] {
      std::lock_guard<std::mutex> lock(link->mutex);
      if (link->stream) link->stream->pump();
    });
    pump();
  }

  void OnWriteDone(bool ok) override {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      writing_ = false;
      if (!ok) return finishLocked(grpc::Status(grpc::CANCELLED, "the client stopped reading the stream"));
    }
    pump();
  }

  void OnCancel() override {
    if (owns_job_) (void)owner_.service().cancel(job_->id());  // a queued job ends at once
    std::lock_guard<std::mutex> lock(mutex_);
    cancelled_ = true;
    if (!writing_) finishLocked(grpc::Status(grpc::CANCELLED, "the client cancelled the call"));
  }

  void OnDone() override {
    {
      std::lock_guard<std::mutex> lock(link_->mutex);
      link_->stream = nullptr;
    }
    job_->unsubscribe(token_);
    delete this;
  }

 private:
  struct Link {
    std::mutex mutex;
    JobStream* stream = nullptr;
  };

  void pump() {
    std::lock_guard<std::mutex> lock(mutex_);
    if (writing_ || finished_) return;
    if (cancelled_) return finishLocked(grpc::Status(grpc::CANCELLED, "the client cancelled the call"));
    const pool::JobSnapshot s = job_->snapshot();
    event_.Clear();
    event_.set_job_id(job_->id());
    if (!pool::isTerminal(s.state)) {
      if (s.version == sent_version_ && sent_any_) return;
      sent_version_ = s.version;
      sent_any_ = true;
      v1::Progress* p = event_.mutable_progress();
      p->set_stage(s.stage);
      p->set_fraction(s.fraction);
      if (s.state == pool::JobState::kQueued) {
        const int64_t pos = owner_.service().queuePosition(*job_);
        p->set_queue_position(int32_t(std::max<int64_t>(0, pos)));
      }
      return write();
    }
    if (s.state != pool::JobState::kSucceeded) return finishLocked(toGrpcStatus(s.status));
    if (!chunked_ && s.arrays_released) {
      return finishLocked(grpc::Status(grpc::FAILED_PRECONDITION,
                                       "job " + job_->id() +
                                           " finished, but its result arrays were released to keep the server's memory "
                                           "bounded (result_memory_bytes); GetJob still has its summary, resubmit "
                                           "the task for the arrays"));
    }
    if (!chunked_) {
      // The caller's vertex order when the request named an upload (upload_order.h).
      absl::StatusOr<UploadOrder> order = owner_.service().uploadOrder(job_->spec());
      if (!order.ok()) return finishLocked(toGrpcStatus(order.status()));
      chunks_ = order->empty() ? toChunks(*s.result, encoding_) : toChunks(inUploadOrder(*s.result, *order), encoding_);
      chunked_ = true;
    }
    if (next_chunk_ < chunks_.size()) {
      *event_.mutable_chunk() = std::move(chunks_[next_chunk_++]);
      return write();
    }
    if (!summary_sent_) {
      summary_sent_ = true;
      *event_.mutable_summary() = toProto(*s.result, s.queue_seconds);
      return write();
    }
    finishLocked(grpc::Status::OK);
  }

  void write() {
    writing_ = true;
    StartWrite(&event_);
  }

  void finishLocked(const grpc::Status& status) {
    if (finished_) return;
    finished_ = true;
    owner_.record(method_, status, start_);
    Finish(status);
  }

  GrpcService& owner_;
  const char* method_;
  pool::JobPtr job_;
  const bool owns_job_;
  const v1::ArrayEncoding encoding_;
  std::shared_ptr<Link> link_;
  uint64_t token_ = 0;
  const Clock::time_point start_ = Clock::now();

  std::mutex mutex_;
  bool writing_ = false, finished_ = false, cancelled_ = false;
  bool sent_any_ = false, chunked_ = false, summary_sent_ = false;
  uint64_t sent_version_ = 0;
  std::vector<v1::ArrayChunk> chunks_;
  size_t next_chunk_ = 0;
  v1::TaskEvent event_;
};

}  // namespace

std::optional<pool::Clock::time_point> deadlineOf(const grpc::CallbackServerContext* ctx) {
  const auto d = ctx->deadline();
  if (d >= std::chrono::system_clock::time_point::max() - std::chrono::hours(24 * 365)) return std::nullopt;
  return pool::Clock::now() + std::chrono::duration_cast<pool::Clock::duration>(d - std::chrono::system_clock::now());
}

GrpcService::GrpcService(const BearerAuth* auth, ServiceMetrics* metrics) : auth_(auth), metrics_(metrics) {}

void GrpcService::record(const char* method, const grpc::Status& status, Clock::time_point start) {
  if (!metrics_) return;
  metrics_->recordRequest(method, codeName(status.error_code()),
                          std::chrono::duration<double>(Clock::now() - start).count());
}

absl::Status GrpcService::admit(Ctx* ctx) const {
  if (auth_) {
    if (absl::Status s = auth_->check(ctx->client_metadata()); !s.ok()) return s;
  }
  if (service_.load() == nullptr) {
    return runtime::withRetryDelay(
        runtime::withReason(absl::UnavailableError("the server is loading its models"), "LOADING"), 1.0);
  }
  return absl::OkStatus();
}

template <typename Body>
grpc::ServerUnaryReactor* GrpcService::unary(Ctx* ctx, const char* method, Body&& body) {
  const Clock::time_point start = Clock::now();
  grpc::ServerUnaryReactor* reactor = ctx->DefaultReactor();
  absl::Status s = admit(ctx);
  if (s.ok()) s = body();
  const grpc::Status g = toGrpcStatus(s);
  record(method, g, start);
  reactor->Finish(g);
  return reactor;
}

grpc::ServerWriteReactor<v1::TaskEvent>* GrpcService::task(Ctx* ctx, const char* method,
                                                           absl::StatusOr<tasks::TaskSpec> spec,
                                                           v1::ArrayEncoding encoding) {
  const Clock::time_point start = Clock::now();
  auto fail = [&](const absl::Status& s) {
    const grpc::Status g = toGrpcStatus(s);
    record(method, g, start);
    return new FailedStream(g);
  };
  if (absl::Status s = admit(ctx); !s.ok()) return fail(s);
  if (!spec.ok()) return fail(spec.status());
  Submission sub;
  sub.spec = *std::move(spec);
  sub.deadline = deadlineOf(ctx);
  absl::StatusOr<pool::JobPtr> job = service().submit(std::move(sub));
  if (!job.ok()) return fail(job.status());
  return new JobStream(*this, method, *job, /*owns_job=*/true, encoding);
}

grpc::ServerReadReactor<v1::UploadMeshRequest>* GrpcService::UploadMesh(Ctx* ctx, v1::UploadMeshResponse* response) {
  return new UploadReactor(*this, ctx, response);
}

grpc::ServerUnaryReactor* GrpcService::GetMesh(Ctx* ctx, const v1::GetMeshRequest* request, v1::MeshInfo* response) {
  return unary(ctx, "GetMesh", [&]() -> absl::Status {
    absl::StatusOr<MeshRecord> r = service().mesh(request->mesh_id());
    if (!r.ok()) return runtime::withField(r.status(), "mesh_id");
    *response = toProto(*r);
    if (request->include_arrays()) {
      absl::StatusOr<std::shared_ptr<const geometry::SurfaceMesh>> m = service().meshStore().mesh(request->mesh_id());
      if (!m.ok()) return runtime::withField(m.status(), "mesh_id");
      // V and F are column-major: written row by row.
      for (Eigen::Index v = 0; v < (*m)->V.rows(); ++v)
        for (int c = 0; c < 3; ++c) response->add_positions((*m)->V(v, c));
      for (Eigen::Index f = 0; f < (*m)->F.rows(); ++f)
        for (int c = 0; c < 3; ++c) response->add_triangles((*m)->F(f, c));
      if (!request->upload_id().empty()) {
        absl::StatusOr<std::shared_ptr<const cache::UploadMap>> upload =
            service().uploadMap(request->mesh_id(), request->upload_id());
        if (!upload.ok()) return runtime::withField(upload.status(), "upload_id");
        if (!(*upload)->skin.empty()) *response->mutable_skin() = toProto((*upload)->skin);
      }
    }
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* GrpcService::ListMeshes(Ctx* ctx, const v1::ListMeshesRequest* request,
                                                  v1::ListMeshesResponse* response) {
  return unary(ctx, "ListMeshes", [&]() -> absl::Status {
    auto page = service().listMeshes(request->page_size(), request->page_token());
    if (!page.ok()) return page.status();
    for (const MeshRecord& r : page->first) *response->add_meshes() = toProto(r);
    response->set_next_page_token(page->second);
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* GrpcService::DeleteMesh(Ctx* ctx, const v1::DeleteMeshRequest* request,
                                                  v1::DeleteMeshResponse* response) {
  return unary(ctx, "DeleteMesh", [&]() -> absl::Status {
    absl::Status s = service().deleteMesh(request->mesh_id());
    if (s.code() == absl::StatusCode::kNotFound) {
      response->set_deleted(false);
      return absl::OkStatus();
    }
    if (!s.ok()) return runtime::withField(s, "mesh_id");
    response->set_deleted(true);
    return absl::OkStatus();
  });
}

grpc::ServerWriteReactor<v1::TaskEvent>* GrpcService::ComputeOperators(Ctx* ctx, const v1::ComputeOperatorsRequest* r) {
  return task(ctx, "ComputeOperators", fromProto(*r), r->array_encoding());
}
grpc::ServerWriteReactor<v1::TaskEvent>* GrpcService::Describe(Ctx* ctx, const v1::DescribeRequest* r) {
  return task(ctx, "Describe", fromProto(*r), r->array_encoding());
}
grpc::ServerWriteReactor<v1::TaskEvent>* GrpcService::Deform(Ctx* ctx, const v1::DeformRequest* r) {
  return task(ctx, "Deform", fromProto(*r), r->array_encoding());
}
grpc::ServerWriteReactor<v1::TaskEvent>* GrpcService::Correspond(Ctx* ctx, const v1::CorrespondRequest* r) {
  return task(ctx, "Correspond", fromProto(*r), r->array_encoding());
}

grpc::ServerUnaryReactor* GrpcService::SubmitJob(Ctx* ctx, const v1::SubmitJobRequest* request, v1::Job* response) {
  return unary(ctx, "SubmitJob", [&]() -> absl::Status {
    absl::StatusOr<Submission> sub = fromProto(*request);
    if (!sub.ok()) return sub.status();
    absl::StatusOr<pool::JobPtr> job = service().submit(*std::move(sub));
    if (!job.ok()) return job.status();
    *response = toProto(**job, service().queuePosition(**job));
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* GrpcService::GetJob(Ctx* ctx, const v1::GetJobRequest* request, v1::Job* response) {
  return unary(ctx, "GetJob", [&]() -> absl::Status {
    absl::StatusOr<pool::JobPtr> job = service().job(request->job_id());
    if (!job.ok()) return job.status();
    *response = toProto(**job, service().queuePosition(**job));
    return absl::OkStatus();
  });
}

grpc::ServerWriteReactor<v1::TaskEvent>* GrpcService::WatchJob(Ctx* ctx, const v1::WatchJobRequest* request) {
  const Clock::time_point start = Clock::now();
  absl::Status s = admit(ctx);
  absl::StatusOr<pool::JobPtr> job = s.ok() ? service().job(request->job_id()) : absl::StatusOr<pool::JobPtr>(s);
  if (!job.ok()) {
    const grpc::Status g = toGrpcStatus(job.status());
    record("WatchJob", g, start);
    return new FailedStream(g);
  }
  return new JobStream(*this, "WatchJob", *job, /*owns_job=*/false, request->array_encoding());
}

grpc::ServerUnaryReactor* GrpcService::CancelJob(Ctx* ctx, const v1::CancelJobRequest* request, v1::Job* response) {
  return unary(ctx, "CancelJob", [&]() -> absl::Status {
    absl::StatusOr<pool::JobPtr> job = service().cancel(request->job_id());
    if (!job.ok()) return job.status();
    *response = toProto(**job, service().queuePosition(**job));
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* GrpcService::ListJobs(Ctx* ctx, const v1::ListJobsRequest* request,
                                                v1::ListJobsResponse* response) {
  return unary(ctx, "ListJobs", [&]() -> absl::Status {
    absl::StatusOr<std::optional<pool::JobState>> state = fromProto(request->state());
    if (!state.ok()) return state.status();
    auto page = service().listJobs(request->limit(), *state, request->page_token());
    if (!page.ok()) return page.status();
    for (const pool::JobPtr& j : page->first) *response->add_jobs() = toProto(*j, service().queuePosition(*j));
    response->set_next_page_token(page->second);
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* GrpcService::ListModels(Ctx* ctx, const v1::ListModelsRequest*,
                                                  v1::ListModelsResponse* response) {
  return unary(ctx, "ListModels", [&]() -> absl::Status {
    const tasks::ModelRegistry& models = service().models();
    for (const auto& m : models.models()) *response->add_models() = toProto(*m, models.isDefault(*m));
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* GrpcService::GetModel(Ctx* ctx, const v1::GetModelRequest* request, v1::ModelInfo* response) {
  return unary(ctx, "GetModel", [&]() -> absl::Status {
    const tasks::ModelRegistry& models = service().models();
    absl::StatusOr<std::shared_ptr<const tasks::ServedModel>> m = models.find(request->name());
    if (!m.ok()) return runtime::withField(m.status(), "name");
    *response = toProto(**m, models.isDefault(**m));
    return absl::OkStatus();
  });
}

}  // namespace meshattn::server
