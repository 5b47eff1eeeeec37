#include "worker/storage/atomic_file.h"

#include <fcntl.h>
#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"

namespace meshattn::storage {
namespace {

namespace fs = std::filesystem;

absl::Status errnoStatus(int err, const std::string& what) {
  const std::string message = absl::StrCat(what, ": ", std::strerror(err));
  switch (err) {
    case EACCES:
    case EPERM:
    case EROFS:
      return absl::PermissionDeniedError(message);
    case ENOSPC:
    case EDQUOT:
    case EFBIG:
      return absl::ResourceExhaustedError(message);
    default:
      return absl::InternalError(message);
  }
}

absl::Status writeAll(int fd, std::string_view bytes, const std::string& path) {
  while (!bytes.empty()) {
    const ssize_t n = ::write(fd, bytes.data(), bytes.size());
    if (n < 0) {
      if (errno == EINTR) continue;
      return errnoStatus(errno, absl::StrCat("cannot write ", path));
    }
    bytes.remove_prefix(static_cast<size_t>(n));
  }
  return absl::OkStatus();
}

void syncDirectory(const std::string& path) {
  const std::string dir = fs::path(path).parent_path().string();
  const int fd = ::open(dir.empty() ? "." : dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) return;
  ::fsync(fd);  // makes the rename durable; a failure here loses durability, not atomicity
  ::close(fd);
}

// The pid in "<name>.tmp.<pid>.<n>", or 0.
int64_t writerPid(std::string_view file_name) {
  const size_t at = file_name.rfind(".tmp.");
  if (at == std::string_view::npos) return 0;
  std::vector<std::string> parts = absl::StrSplit(std::string(file_name.substr(at + 5)), '.');
  int64_t pid = 0, n = 0;
  if (parts.size() != 2 || !absl::SimpleAtoi(parts[0], &pid) || !absl::SimpleAtoi(parts[1], &n)) return 0;
  return pid;
}

}  // namespace

std::string atomicTemporaryName(const std::string& path) {
  static std::atomic<uint64_t> counter{0};
  return absl::StrCat(path, ".tmp.", ::getpid(), ".", counter.fetch_add(1));
}

bool isAtomicTemporary(std::string_view file_name) { return writerPid(file_name) > 0; }

absl::Status writeFileAtomically(const std::string& path, std::string_view bytes) {
  const std::string tmp = atomicTemporaryName(path);
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
  if (fd < 0) return errnoStatus(errno, absl::StrCat("cannot create ", tmp));
  absl::Status s = writeAll(fd, bytes, tmp);
  if (s.ok() && ::fsync(fd) != 0) s = errnoStatus(errno, absl::StrCat("cannot sync ", tmp));
  if (::close(fd) != 0 && s.ok()) s = errnoStatus(errno, absl::StrCat("cannot close ", tmp));
  if (s.ok() && ::rename(tmp.c_str(), path.c_str()) != 0) {
    s = errnoStatus(errno, absl::StrCat("cannot rename ", tmp, " to ", path));
  }
  if (!s.ok()) {
    ::unlink(tmp.c_str());
    return s;
  }
  syncDirectory(path);
  return absl::OkStatus();
}

int64_t sweepAtomicTemporaries(const std::string& directory, double max_age_seconds) {
  int64_t removed = 0;
  std::error_code ec;
  const auto now = fs::file_time_type::clock::now();
  for (auto it = fs::recursive_directory_iterator(directory, fs::directory_options::skip_permission_denied, ec);
       !ec && it != fs::recursive_directory_iterator(); it.increment(ec)) {
    if (!it->is_regular_file(ec)) continue;
    const std::string name = it->path().filename().string();
    const int64_t pid = writerPid(name);
    if (pid <= 0) continue;
    const bool writer_gone = pid != ::getpid() && ::kill(static_cast<pid_t>(pid), 0) != 0 && errno == ESRCH;
    const auto written = fs::last_write_time(it->path(), ec);
    const double age = ec ? 0.0 : std::chrono::duration<double>(now - written).count();
    if (writer_gone || age > max_age_seconds) {
      if (fs::remove(it->path(), ec)) ++removed;
    }
  }
  return removed;
}

}  // namespace meshattn::storage
