// KernelPath: meshattn's fast kernels, or the reference implementations they are tested against,
// chosen for the whole process at run time.
//
//   kFast       the supernodal triangular solve (sparse_cholesky.h), the tall-skinny Krylov
//               products (tall_skinny_products.h), oneDNN's sgemm (nn/gemm.h), the fused
//               attention kernel (nn/attention_kernel.h), the vectorised element-wise passes of
//               the complex MLPs and the gradient features
//   kReference  CHOLMOD's own solve, Eigen's products, LibTorch's mm and element-wise operators,
//               the reference attention kernel: portable code with no target clones, for a CPU
//               or a result the fast path is suspected on
//
// The initial choice is the environment's MESHATTN_KERNELS ("fast", the default, or
// "reference"); setKernelPath changes it (tests and benchmarks run both in one process). Both
// paths agree to float rounding at any thread count.
#pragma once

#include <optional>
#include <string_view>

namespace meshattn::geometry {

enum class KernelPath { kFast, kReference };

KernelPath kernelPath();
void setKernelPath(KernelPath path);
const char* kernelPathName(KernelPath path);  // "fast", "reference"
std::optional<KernelPath> parseKernelPath(std::string_view name);

// Sets the path for a scope and restores the previous one (tests, benchmarks).
class ScopedKernelPath {
 public:
  explicit ScopedKernelPath(KernelPath path) : previous_(kernelPath()) { setKernelPath(path); }
  ~ScopedKernelPath() { setKernelPath(previous_); }
  ScopedKernelPath(const ScopedKernelPath&) = delete;
  ScopedKernelPath& operator=(const ScopedKernelPath&) = delete;

 private:
  KernelPath previous_;
};

}  // namespace meshattn::geometry
