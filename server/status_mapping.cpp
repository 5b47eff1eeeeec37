#include "server/status_mapping.h"

#include <cmath>

#include "google/rpc/status.pb.h"
#include "worker/runtime/status_details.h"

namespace meshattn::server {

grpc::Status toGrpcStatus(const absl::Status& status) {
  if (status.ok()) return grpc::Status::OK;
  const std::string message(status.message());
  google::rpc::Status rpc;
  rpc.set_code(int(status.code()));
  rpc.set_message(message);
  if (auto field = runtime::fieldOf(status)) {
    google::rpc::BadRequest bad;
    auto* v = bad.add_field_violations();
    v->set_field(*field);
    v->set_description(message);
    rpc.add_details()->PackFrom(bad);
  }
  if (auto delay = runtime::retryDelayOf(status)) {
    google::rpc::RetryInfo retry;
    const double whole = std::floor(*delay);
    retry.mutable_retry_delay()->set_seconds(int64_t(whole));
    retry.mutable_retry_delay()->set_nanos(int32_t((*delay - whole) * 1e9));
    rpc.add_details()->PackFrom(retry);
  }
  if (auto reason = runtime::reasonOf(status)) {
    google::rpc::ErrorInfo info;
    info.set_reason(*reason);
    info.set_domain("meshattn");
    rpc.add_details()->PackFrom(info);
  }
  return grpc::Status(grpc::StatusCode(int(status.code())), message, rpc.SerializeAsString());
}

std::string codeName(grpc::StatusCode code) {
  switch (code) {
    case grpc::OK:
      return "OK";
    case grpc::CANCELLED:
      return "CANCELLED";
    case grpc::UNKNOWN:
      return "UNKNOWN";
    case grpc::INVALID_ARGUMENT:
      return "INVALID_ARGUMENT";
    case grpc::DEADLINE_EXCEEDED:
      return "DEADLINE_EXCEEDED";
    case grpc::NOT_FOUND:
      return "NOT_FOUND";
    case grpc::ALREADY_EXISTS:
      return "ALREADY_EXISTS";
    case grpc::PERMISSION_DENIED:
      return "PERMISSION_DENIED";
    case grpc::RESOURCE_EXHAUSTED:
      return "RESOURCE_EXHAUSTED";
    case grpc::FAILED_PRECONDITION:
      return "FAILED_PRECONDITION";
    case grpc::ABORTED:
      return "ABORTED";
    case grpc::OUT_OF_RANGE:
      return "OUT_OF_RANGE";
    case grpc::UNIMPLEMENTED:
      return "UNIMPLEMENTED";
    case grpc::INTERNAL:
      return "INTERNAL";
    case grpc::UNAVAILABLE:
      return "UNAVAILABLE";
    case grpc::DATA_LOSS:
      return "DATA_LOSS";
    case grpc::UNAUTHENTICATED:
      return "UNAUTHENTICATED";
    default:
      return "CODE_" + std::to_string(int(code));
  }
}

}  // namespace meshattn::server
