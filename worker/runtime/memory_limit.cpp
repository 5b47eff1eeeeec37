#include "worker/runtime/memory_limit.h"

#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <string>

namespace meshattn::runtime {
namespace {

// The first number in a cgroup file, or 0 when absent or "max".
int64_t readLimit(const char* path) {
  std::ifstream in(path);
  std::string text;
  if (!(in >> text) || text == "max") return 0;
  try {
    const long long v = std::stoll(text);
    return v > 0 ? static_cast<int64_t>(v) : 0;
  } catch (...) {
    return 0;
  }
}

// The process's virtual size now (/proc/self/statm, first field, in pages).
int64_t mappedBytes() {
  std::ifstream in("/proc/self/statm");
  int64_t pages = 0;
  if (!(in >> pages)) return 0;
  return pages * ::sysconf(_SC_PAGESIZE);
}

}  // namespace

int64_t memoryLimitBytes() {
  const int64_t physical = static_cast<int64_t>(::sysconf(_SC_PHYS_PAGES)) * ::sysconf(_SC_PAGESIZE);
  int64_t limit = physical > 0 ? physical : int64_t{1} << 32;
  for (const char* path : {"/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"}) {
    const int64_t cgroup = readLimit(path);
    if (cgroup > 0) limit = std::min(limit, cgroup);  // v1 reports a huge number when unlimited
  }
  // An address-space cap (ulimit -v) bounds what can be allocated too, less what the process has
  // mapped already (code, thread stacks and arenas, LibTorch: gigabytes before any request).
  rlimit as{};
  if (::getrlimit(RLIMIT_AS, &as) == 0 && as.rlim_cur != RLIM_INFINITY) {
    limit = std::min<int64_t>(limit, std::max<int64_t>(static_cast<int64_t>(as.rlim_cur) - mappedBytes(), 0));
  }
  return limit;
}

int64_t defaultMemoryBudgetBytes(double fraction) {
  return static_cast<int64_t>(fraction * static_cast<double>(memoryLimitBytes()));
}

std::string formatBytes(int64_t bytes) {
  char text[32];
  if (bytes >= 1'000'000'000) {
    std::snprintf(text, sizeof text, "%.1f GB", bytes / 1e9);
  } else {
    std::snprintf(text, sizeof text, "%.1f MB", bytes / 1e6);
  }
  return text;
}

}  // namespace meshattn::runtime
