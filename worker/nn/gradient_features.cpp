#include "worker/nn/gradient_features.h"

#include <ATen/Parallel.h>
#include <torch/autograd.h>
#include <torch/torch.h>

#include <cmath>
#include <cstdint>
#include <cstring>

#include "worker/geometry/kernel_path.h"
#include "worker/nn/lanes.h"
#include "worker/nn/mesh_autograd.h"

namespace meshattn::nn {
namespace {

// (sum_j a_ij q_j[o], the same at o + c and at o + 2c) over row i of A, for one lane group
// (T = Lanes) or one channel (T = float); q rows have 3c floats.
template <typename T>
inline void rowSums(const SparseF& A, int64_t i, const float* q, int64_t c, int64_t o, T& s0, T& s1, T& s2) {
  const int* inner = A.innerIndexPtr();
  const float* values = A.valuePtr();
  s0 = s1 = s2 = T{};
  for (int p = A.outerIndexPtr()[i]; p < A.outerIndexPtr()[i + 1]; ++p) {
    const float a = values[p];
    const float* row = q + static_cast<int64_t>(inner[p]) * 3 * c + o;
    T v0, v1, v2;  // unaligned loads
    std::memcpy(&v0, row, sizeof(T));
    std::memcpy(&v1, row + c, sizeof(T));
    std::memcpy(&v2, row + 2 * c, sizeof(T));
    s0 += a * v0;
    s1 += a * v1;
    s2 += a * v2;
  }
}

// x = tanh(x) on 16 lanes, within 4e-7 relative of the correctly rounded value. |x| < 1/2: the Taylor
// series to x^15 (truncation below 1e-8 relative). Otherwise 1 - 2 / (e^{2|x|} + 1) with lanes.h's
// exponential; |x| is clamped at 9.5, where tanh is 1 in float.
inline void tanhInPlace(Lanes& x) {
  const Lanes zero{};
  const LaneBits bits = (LaneBits)x;
  Lanes a = (Lanes)(bits & 0x7fffffff);
  a = a < 9.5f ? a : zero + 9.5f;
  // Small |x|.
  const Lanes a2 = a * a;
  Lanes series = zero - 929569.0f / 638512875.0f;
  series = series * a2 + 21844.0f / 6081075.0f;
  series = series * a2 - 1382.0f / 155925.0f;
  series = series * a2 + 62.0f / 2835.0f;
  series = series * a2 - 17.0f / 315.0f;
  series = series * a2 + 2.0f / 15.0f;
  series = series * a2 - 1.0f / 3.0f;
  series = a + a * a2 * series;
  // Large |x|: e^{2|x|}.
  Lanes e = a + a;
  expInPlace(e);
  const Lanes large = 1.0f - 2.0f / (e + 1.0f);
  const Lanes result = a < 0.5f ? series : large;
  x = (Lanes)(((LaneBits)result) | (bits & static_cast<int32_t>(0x80000000u)));
}

// z = grad u, w = A z and f = tanh(z_x w_x + z_y w_y) for rows [begin, end) into out ([V, c],
// row-major), 16 channels at a time with the sums in registers.
// Compiled for x86-64-v4 (AVX-512), x86-64-v3 (AVX2 with FMA) and baseline x86-64; the loader
// picks the best the CPU has. (A plain "avx2" clone would have no fused multiply-add.)
__attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default"))) void featureRows(
    const SparseF& gx, const SparseF& gy, const float* q, int64_t c, int64_t begin, int64_t end, float* out) {
  const int64_t vector_end = c - c % kLanes;
  for (int64_t i = begin; i < end; ++i) {
    float* o = out + i * c;
    for (int64_t k = 0; k < vector_end; k += kLanes) {
      Lanes zx, x1, x2, zy, y1, y2;  // x: grad_x of [u, u A_re^T, u A_im^T]; y: grad_y
      rowSums(gx, i, q, c, k, zx, x1, x2);
      rowSums(gy, i, q, c, k, zy, y1, y2);
      Lanes f = zx * (x1 - y2) + zy * (x2 + y1);
      tanhInPlace(f);
      std::memcpy(o + k, &f, sizeof f);
    }
    for (int64_t k = vector_end; k < c; ++k) {
      float zx, x1, x2, zy, y1, y2;
      rowSums(gx, i, q, c, k, zx, x1, x2);
      rowSums(gy, i, q, c, k, zy, y1, y2);
      o[k] = std::tanh(zx * (x1 - y2) + zy * (x2 + y1));
    }
  }
}

struct GradientOperators : torch::CustomClassHolder {
  explicit GradientOperators(const MeshTensors& mesh)
      : gx(mesh.grad_x), gx_t(mesh.grad_x_t), gy(mesh.grad_y), gy_t(mesh.grad_y_t) {}
  std::shared_ptr<const SparseF> gx, gx_t, gy, gy_t;
};

class GradientFeaturesFunction : public torch::autograd::Function<GradientFeaturesFunction> {
 public:
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& q,
                               c10::intrusive_ptr<GradientOperators> ops) {
    const torch::Tensor qc = q.contiguous();
    const int64_t v = qc.size(0), c = qc.size(1) / 3;
    torch::Tensor f = torch::empty({v, c}, qc.options());
    const float* qp = qc.data_ptr<float>();
    float* fp = f.data_ptr<float>();
    at::parallel_for(0, v, 256,
                     [&](int64_t begin, int64_t end) { featureRows(*ops->gx, *ops->gy, qp, c, begin, end, fp); });
    ctx->saved_data["operators"] = c10::IValue::make_capsule(ops);
    ctx->save_for_backward({q, f});
    return f;
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grads) {
    const auto saved = ctx->get_saved_variables();
    const torch::Tensor &q = saved[0], &f = saved[1];
    auto ops = c10::static_intrusive_pointer_cast<GradientOperators>(ctx->saved_data["operators"].toCapsule());
    const int64_t c = f.size(1);
    const torch::Tensor gq_x = sparseApply(ops->gx, ops->gx_t, q), gq_y = sparseApply(ops->gy, ops->gy_t, q);
    const torch::Tensor zx = gq_x.narrow(1, 0, c), zy = gq_y.narrow(1, 0, c);
    const torch::Tensor wx = gq_x.narrow(1, c, c) - gq_y.narrow(1, 2 * c, c);
    const torch::Tensor wy = gq_x.narrow(1, 2 * c, c) + gq_y.narrow(1, c, c);
    const torch::Tensor d = grads[0] * (1 - f * f);
    const torch::Tensor dzx = d * zx, dzy = d * zy;
    const torch::Tensor dq = sparseApply(ops->gx_t, ops->gx, torch::cat({d * wx, dzx, dzy}, 1)) +
                             sparseApply(ops->gy_t, ops->gy, torch::cat({d * wy, dzy, -dzx}, 1));
    return {dq, torch::Tensor()};
  }
};

}  // namespace

torch::Tensor gradientFeatures(const MeshTensors& mesh, const torch::Tensor& q) {
  TORCH_CHECK(mesh.grad_x && mesh.grad_y && mesh.grad_x_t && mesh.grad_y_t,
              "gradientFeatures: the mesh has no vertex gradient operators");
  TORCH_CHECK(q.dim() == 2 && q.size(0) == mesh.num_vertices && q.size(1) % 3 == 0 && q.size(1) > 0,
              "gradientFeatures: q must be [", mesh.num_vertices, ", 3C], got ", q.sizes());
  TORCH_CHECK(q.scalar_type() == torch::kFloat32, "gradientFeatures: q must be float32, got ", q.scalar_type());
  if (geometry::kernelPath() == geometry::KernelPath::kReference) {
    // The unfused formula: z = grad u, w = A z on the complex gradients, f = tanh(Re(conj(z) w)).
    const int64_t c = q.size(1) / 3;
    const torch::Tensor gx = sparseApply(mesh.grad_x, mesh.grad_x_t, q),
                        gy = sparseApply(mesh.grad_y, mesh.grad_y_t, q);
    const torch::Tensor wx = gx.narrow(1, c, c) - gy.narrow(1, 2 * c, c);
    const torch::Tensor wy = gx.narrow(1, 2 * c, c) + gy.narrow(1, c, c);
    return torch::tanh(gx.narrow(1, 0, c) * wx + gy.narrow(1, 0, c) * wy);
  }
  return GradientFeaturesFunction::apply(q, c10::make_intrusive<GradientOperators>(mesh));
}

}  // namespace meshattn::nn
