// Model packages: one versioned file with a model's config and weights.
//
//   "MESHATTN-MODEL\n" | format version u32 | config length u64 | config JSON | LibTorch archive
//     | SHA-256 of everything before it (version 2: a checksummed file, checksummed_file.h)
//
// Version 1 (the same without the checksum) still loads. Loading checks the magic, the version,
// the checksum and the config (parseModelConfig), builds the network from the config and loads
// the weights into it; any mismatch is an error naming the problem (DATA_LOSS for a damaged file).
#pragma once

#include <string>

#include "absl/status/statusor.h"
#include "worker/nn/model.h"

namespace meshattn::nn {

inline constexpr uint32_t kModelFormatVersion = 2;  // written; 1 and 2 are read

absl::Status saveModel(const std::string& path, MeshModel& model);
absl::StatusOr<MeshModel> loadModel(const std::string& path);

}  // namespace meshattn::nn
