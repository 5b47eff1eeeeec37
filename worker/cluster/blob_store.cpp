#include "worker/cluster/blob_store.h"

#include <sys/stat.h>

#include <cerrno>
#include <cstdio>
#include <filesystem>

#include "absl/strings/str_cat.h"
#include "worker/cache/checksummed_file.h"
#include "worker/cache/content_hash.h"

namespace meshattn::cluster {
namespace {

constexpr std::string_view kMagic = "MABLOB01";

bool validKind(std::string_view kind) {
  if (kind.empty() || kind.size() > 32) return false;
  for (char c : kind) {
    if (c < 'a' || c > 'z') return false;
  }
  return true;
}

bool isHexDigest(std::string_view s) {
  if (s.size() != 64) return false;
  for (char c : s) {
    if (!((c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'))) return false;
  }
  return true;
}

}  // namespace

absl::Status checkBlobKey(const std::string& key) {
  const size_t slash = key.find('/');
  if (slash == std::string::npos || !validKind(std::string_view(key).substr(0, slash)) ||
      !isHexDigest(std::string_view(key).substr(slash + 1))) {
    return absl::InvalidArgumentError(absl::StrCat("malformed blob key \"", key.substr(0, 100), "\""));
  }
  return absl::OkStatus();
}

std::string blobKey(std::string_view kind, std::string_view bytes) {
  return absl::StrCat(std::string(kind), "/", cache::toHex(cache::sha256(bytes)));
}

absl::StatusOr<std::unique_ptr<VolumeBlobStore>> VolumeBlobStore::open(VolumeBlobStoreOptions options) {
  if (options.directory.empty()) return absl::InvalidArgumentError("the blob store needs a directory");
  std::error_code ec;
  std::filesystem::create_directories(options.directory, ec);
  if (ec) return absl::PermissionDeniedError(absl::StrCat("cannot create ", options.directory, ": ", ec.message()));
  return std::unique_ptr<VolumeBlobStore>(new VolumeBlobStore(std::move(options)));
}

std::string VolumeBlobStore::pathFor(const std::string& key) const {
  const size_t slash = key.find('/');
  return absl::StrCat(options_.directory, "/", key.substr(0, slash), "/", key.substr(slash + 1, 2), "/",
                      key.substr(slash + 1), ".blob");
}

absl::StatusOr<std::string> VolumeBlobStore::put(std::string_view kind, std::string_view bytes) {
  if (!validKind(kind))
    return absl::InvalidArgumentError(absl::StrCat("invalid blob kind \"", std::string(kind).substr(0, 40), "\""));
  std::string key = blobKey(kind, bytes);
  const std::string path = pathFor(key);
  struct stat st;
  // Write once: a present file holds these bytes (its name is their hash); a damaged one is
  // found by the next read, which reports DATA_LOSS, and rewritten by the next put after remove.
  if (::stat(path.c_str(), &st) == 0) return key;
  // Not kept in memory: the writer (a worker storing a result) rarely reads it back; readers fill
  // their own caches.
  if (absl::Status s = cache::writeChecksummedFile(path, kMagic, bytes); !s.ok()) return s;
  return key;
}

absl::StatusOr<std::shared_ptr<const std::string>> VolumeBlobStore::get(const std::string& key) {
  if (absl::Status s = checkBlobKey(key); !s.ok()) return s;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (auto it = index_.find(key); it != index_.end()) {
      lru_.splice(lru_.begin(), lru_, it->second);
      return it->second->second;
    }
    ++disk_reads_;
  }
  absl::StatusOr<std::string> bytes = cache::readChecksummedFile(pathFor(key), kMagic);
  if (!bytes.ok()) {
    if (absl::IsNotFound(bytes.status())) return absl::NotFoundError(absl::StrCat("blob ", key, " is not stored"));
    return absl::DataLossError(absl::StrCat("blob ", key, ": ", bytes.status().message()));
  }
  if (blobKey(std::string_view(key).substr(0, key.find('/')), *bytes) != key) {
    return absl::DataLossError(absl::StrCat("blob ", key, " holds other bytes than its key names"));
  }
  auto shared = std::make_shared<const std::string>(std::move(*bytes));
  std::lock_guard<std::mutex> lock(mutex_);
  // Cached only if still stored: a remove() that ran since the read (it deletes the file under
  // this lock) must not leave a copy in memory that outlives the blob.
  struct stat st;
  if (::stat(pathFor(key).c_str(), &st) == 0) rememberLocked(key, shared);
  return shared;
}

absl::Status VolumeBlobStore::remove(const std::string& key) {
  if (absl::Status s = checkBlobKey(key); !s.ok()) return s;
  std::lock_guard<std::mutex> lock(mutex_);  // with the file's removal: see get()
  if (auto it = index_.find(key); it != index_.end()) {
    memory_bytes_ -= int64_t(it->second->second->size());
    lru_.erase(it->second);
    index_.erase(it);
  }
  const std::string path = pathFor(key);
  if (std::remove(path.c_str()) != 0 && errno != ENOENT) {
    return absl::InternalError(absl::StrCat("cannot remove ", path));
  }
  return absl::OkStatus();
}

int64_t VolumeBlobStore::storedBytes(const std::string& key) {
  if (!checkBlobKey(key).ok()) return 0;
  struct stat st;
  return ::stat(pathFor(key).c_str(), &st) == 0 ? int64_t(st.st_size) : 0;
}

int64_t VolumeBlobStore::diskReads() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return disk_reads_;
}

void VolumeBlobStore::rememberLocked(const std::string& key, std::shared_ptr<const std::string> bytes) {
  if (index_.count(key) || int64_t(bytes->size()) > options_.memory_budget_bytes) return;
  memory_bytes_ += int64_t(bytes->size());
  lru_.emplace_front(key, std::move(bytes));
  index_[key] = lru_.begin();
  while (memory_bytes_ > options_.memory_budget_bytes && !lru_.empty()) {
    memory_bytes_ -= int64_t(lru_.back().second->size());
    index_.erase(lru_.back().first);
    lru_.pop_back();
  }
}

}  // namespace meshattn::cluster
