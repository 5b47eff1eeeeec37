#include "worker/nn/model_package.h"

#include <torch/torch.h>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "absl/strings/str_cat.h"
#include "worker/cache/checksummed_file.h"

namespace meshattn::nn {
namespace {
constexpr char kMagic[] = "MESHATTN-MODEL\n";
constexpr size_t kMagicSize = sizeof(kMagic) - 1;
}  // namespace

absl::Status saveModel(const std::string& path, MeshModel& model) {
  std::ostringstream weights(std::ios::binary);
  try {
    torch::serialize::OutputArchive archive;
    model->save(archive);
    archive.save_to(weights);
  } catch (const c10::Error& e) {
    return absl::InternalError(absl::StrCat("cannot serialise the model: ", e.what_without_backtrace()));
  }
  const std::string config = modelConfigToJson(model->config);
  const uint32_t version = kModelFormatVersion;
  const uint64_t length = config.size();
  std::string payload;
  payload.append(reinterpret_cast<const char*>(&version), sizeof version);
  payload.append(reinterpret_cast<const char*>(&length), sizeof length);
  payload += config;
  payload += weights.str();
  return cache::writeChecksummedFile(path, std::string_view(kMagic, kMagicSize), payload);
}

absl::StatusOr<MeshModel> loadModel(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat("cannot open model file '", path, "'"));
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const size_t header = kMagicSize + sizeof(uint32_t) + sizeof(uint64_t);
  if (bytes.size() < header || bytes.compare(0, kMagicSize, kMagic) != 0) {
    return absl::InvalidArgumentError(absl::StrCat("'", path, "' is not a meshattn model file"));
  }
  uint32_t version = 0;
  uint64_t length = 0;
  std::memcpy(&version, bytes.data() + kMagicSize, sizeof version);
  std::memcpy(&length, bytes.data() + kMagicSize + sizeof version, sizeof length);
  if (version != 1 && version != kModelFormatVersion) {
    return absl::InvalidArgumentError(absl::StrCat("'", path, "' has model format version ", version,
                                                   "; this build reads versions 1 to ", kModelFormatVersion));
  }
  if (version >= 2) {  // checksummed: verified before a byte of it is used, then the digest dropped
    absl::StatusOr<std::string_view> payload =
        cache::unsealChecksummed(bytes, std::string_view(kMagic, kMagicSize), "'" + path + "'");
    if (!payload.ok()) return payload.status();
    bytes.resize(kMagicSize + payload->size());
  }
  if (length > bytes.size() - header) return absl::InvalidArgumentError(absl::StrCat("'", path, "' is truncated"));
  absl::StatusOr<ModelConfig> config = parseModelConfig(bytes.substr(header, length));
  if (!config.ok()) return absl::InvalidArgumentError(absl::StrCat("'", path, "': ", config.status().message()));
  MeshModel model(*config);
  try {
    std::istringstream weights(bytes.substr(header + length), std::ios::binary);
    torch::serialize::InputArchive archive;
    archive.load_from(weights);
    model->load(archive);
  } catch (const c10::Error& e) {
    return absl::InvalidArgumentError(
        absl::StrCat("'", path, "': weights do not match the config: ", e.what_without_backtrace()));
  }
  return model;
}

}  // namespace meshattn::nn
