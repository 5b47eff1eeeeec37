// The one place where errors become gRPC statuses.
//
// absl codes equal gRPC codes; the details attached by status_details.h become the standard
// google.rpc details in the `grpc-status-details-bin` trailer: a field -> BadRequest, a retry
// delay -> RetryInfo, a reason -> ErrorInfo (domain "meshattn").
#pragma once

#include <grpcpp/support/status.h>

#include <string>

#include "absl/status/status.h"

namespace meshattn::server {

grpc::Status toGrpcStatus(const absl::Status& status);

// "OK", "INVALID_ARGUMENT", ... (the metric label).
std::string codeName(grpc::StatusCode code);

}  // namespace meshattn::server
