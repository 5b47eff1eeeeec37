#include "worker/cache/checksummed_file.h"

#include <filesystem>
#include <fstream>
#include <iterator>

#include "absl/strings/str_cat.h"
#include "worker/cache/content_hash.h"
#include "worker/storage/atomic_file.h"

namespace meshattn::cache {
namespace {
constexpr size_t kDigestSize = sizeof(Digest);
}  // namespace

std::string sealChecksummed(std::string_view magic, std::string_view payload) {
  std::string bytes;
  bytes.reserve(magic.size() + payload.size() + kDigestSize);
  bytes.append(magic);
  bytes.append(payload);
  const Digest d = sha256(bytes);
  bytes.append(reinterpret_cast<const char*>(d.data()), d.size());
  return bytes;
}

absl::StatusOr<std::string_view> unsealChecksummed(std::string_view bytes, std::string_view magic,
                                                   std::string_view what) {
  if (bytes.substr(0, magic.size()) != magic.substr(0, bytes.size())) {
    return absl::DataLossError(absl::StrCat(std::string(what), " has a bad magic number"));
  }
  if (bytes.size() < magic.size() + kDigestSize) {
    return absl::DataLossError(absl::StrCat(std::string(what), " is truncated: ", bytes.size(), " bytes"));
  }
  const std::string_view sealed = bytes.substr(0, bytes.size() - kDigestSize);
  const Digest d = sha256(sealed);
  if (bytes.substr(sealed.size()) != std::string_view(reinterpret_cast<const char*>(d.data()), d.size())) {
    return absl::DataLossError(absl::StrCat(std::string(what), " fails its checksum"));
  }
  return sealed.substr(magic.size());
}

absl::Status writeChecksummedFile(const std::string& path, std::string_view magic, std::string_view payload,
                                  std::string* file_sha256) {
  std::error_code ec;
  const std::filesystem::path parent = std::filesystem::path(path).parent_path();
  if (!parent.empty()) std::filesystem::create_directories(parent, ec);
  const std::string sealed = sealChecksummed(magic, payload);
  if (absl::Status s = storage::writeFileAtomically(path, sealed); !s.ok()) return s;
  if (file_sha256) *file_sha256 = toHex(sha256(sealed));
  return absl::OkStatus();
}

absl::StatusOr<std::string> readChecksummedFile(const std::string& path, std::string_view magic,
                                                std::string* file_sha256) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat("cannot read ", path));
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  absl::StatusOr<std::string_view> payload = unsealChecksummed(bytes, magic, path);
  if (!payload.ok()) return payload.status();
  if (file_sha256) *file_sha256 = toHex(sha256(bytes));
  return std::string(*payload);
}

}  // namespace meshattn::cache
