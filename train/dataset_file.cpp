#include "train/dataset_file.h"

#include <filesystem>
#include <fstream>
#include <sstream>

#include "worker/cache/content_hash.h"
#include "worker/storage/atomic_file.h"

namespace meshattn::train {

bool writeDatasetFile(const std::string& path, std::string_view magic, const std::string& payload) {
  std::string bytes(magic);
  bytes += payload;
  const cache::Digest digest = cache::sha256(bytes);
  bytes.append(reinterpret_cast<const char*>(digest.data()), digest.size());
  std::error_code ec;
  std::filesystem::create_directories(std::filesystem::path(path).parent_path(), ec);
  return storage::writeFileAtomically(path, bytes).ok();
}

std::optional<std::string> readDatasetFile(const std::string& path, std::string_view magic) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return std::nullopt;
  std::stringstream s;
  s << in.rdbuf();
  const std::string bytes = s.str();
  if (bytes.size() < magic.size() + 32 || bytes.compare(0, magic.size(), magic) != 0) return std::nullopt;
  const cache::Digest digest = cache::sha256(std::string_view(bytes).substr(0, bytes.size() - 32));
  if (std::memcmp(digest.data(), bytes.data() + bytes.size() - 32, 32) != 0) return std::nullopt;
  return bytes.substr(magic.size(), bytes.size() - 32 - magic.size());
}

}  // namespace meshattn::train
