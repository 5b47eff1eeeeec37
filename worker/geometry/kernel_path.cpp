#include "worker/geometry/kernel_path.h"

#include <atomic>
#include <cstdio>
#include <cstdlib>

namespace meshattn::geometry {
namespace {

KernelPath initialPath() {
  const char* env = std::getenv("MESHATTN_KERNELS");
  if (env == nullptr || *env == '\0') return KernelPath::kFast;
  if (const std::optional<KernelPath> path = parseKernelPath(env)) return *path;
  std::fprintf(stderr, "MESHATTN_KERNELS=%s is neither \"fast\" nor \"reference\": using the fast kernels\n", env);
  return KernelPath::kFast;
}

std::atomic<KernelPath>& current() {
  static std::atomic<KernelPath> path{initialPath()};
  return path;
}

}  // namespace

KernelPath kernelPath() { return current().load(std::memory_order_relaxed); }
void setKernelPath(KernelPath path) { current().store(path); }

const char* kernelPathName(KernelPath path) { return path == KernelPath::kFast ? "fast" : "reference"; }

std::optional<KernelPath> parseKernelPath(std::string_view name) {
  if (name == "fast") return KernelPath::kFast;
  if (name == "reference") return KernelPath::kReference;
  return std::nullopt;
}

}  // namespace meshattn::geometry
