// Model packages: one versioned file with a model's config and weights.
//
//   "MESHATTN-MODEL\n" | format version u32 | config length u64 | config JSON | LibTorch archive
//
// Loading checks the magic, the version and the config (parseModelConfig), builds the network
// from the config and loads the weights into it; any mismatch is an error naming the problem.
#pragma once

#include <string>

#include "absl/status/statusor.h"
#include "worker/nn/model.h"

namespace meshattn::nn {

inline constexpr uint32_t kModelFormatVersion = 1;

absl::Status saveModel(const std::string& path, MeshModel& model);
absl::StatusOr<MeshModel> loadModel(const std::string& path);

}  // namespace meshattn::nn
