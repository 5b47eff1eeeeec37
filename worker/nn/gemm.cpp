#include "worker/nn/gemm.h"

#include <oneapi/dnnl/dnnl.h>
#include <torch/autograd.h>
#include <torch/torch.h>

#include "worker/geometry/kernel_path.h"

namespace meshattn::nn {
namespace {

// A 2-D float view as oneDNN's (transpose flag, leading dimension) of a row-major matrix, or a
// contiguous copy when its strides fit neither layout.
struct Operand {
  torch::Tensor tensor;
  char transpose = 'N';
  int64_t leading = 0;
};

Operand operand(const torch::Tensor& t) {
  const int64_t rows = t.size(0), cols = t.size(1);
  if (t.stride(1) == 1 && t.stride(0) >= std::max<int64_t>(cols, 1)) return {t, 'N', t.stride(0)};
  if (t.stride(0) == 1 && t.stride(1) >= std::max<int64_t>(rows, 1)) return {t, 'T', t.stride(1)};
  const torch::Tensor c = t.contiguous();
  return {c, 'N', std::max<int64_t>(cols, 1)};
}

// out = a b + beta out, out [m, n] contiguous.
void multiplyInto(const torch::Tensor& a, const torch::Tensor& b, float beta, torch::Tensor& out) {
  const int64_t m = a.size(0), k = a.size(1), n = b.size(1);
  if (m == 0 || n == 0) return;
  if (k == 0) {
    if (beta == 0.0f) out.zero_();
    return;
  }
  const Operand A = operand(a), B = operand(b);
  sgemm(A.transpose, B.transpose, m, n, k, 1.0f, A.tensor.data_ptr<float>(), A.leading, B.tensor.data_ptr<float>(),
        B.leading, beta, out.data_ptr<float>(), std::max<int64_t>(n, 1));
}

torch::Tensor gemmRaw(const torch::Tensor& a, const torch::Tensor& b, const torch::Tensor& c) {
  const int64_t m = a.size(0), n = b.size(1);
  torch::Tensor out;
  if (c.defined()) {
    out = c.expand({m, n}).contiguous();
    if (out.data_ptr() == c.data_ptr()) out = out.clone();  // never write into c
  } else {
    out = torch::empty({m, n}, a.options());
  }
  multiplyInto(a, b, c.defined() ? 1.0f : 0.0f, out);
  return out;
}

class GemmFunction : public torch::autograd::Function<GemmFunction> {
 public:
  // c: the added term, or an empty tensor for none (autograd needs a defined tensor in every slot).
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& a, const torch::Tensor& b,
                               const torch::Tensor& c, bool has_c) {
    ctx->save_for_backward({a, b});
    ctx->saved_data["c_sizes"] = c.sizes().vec();
    ctx->saved_data["has_c"] = has_c;
    return gemmRaw(a, b, has_c ? c : torch::Tensor());
  }
  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grads) {
    const auto saved = ctx->get_saved_variables();
    const torch::Tensor &a = saved[0], &b = saved[1], &g = grads[0];
    torch::Tensor ga, gb, gc;
    if (ctx->needs_input_grad(0)) ga = gemmRaw(g, b.t(), {});
    if (ctx->needs_input_grad(1)) gb = gemmRaw(a.t(), g, {});
    if (ctx->saved_data["has_c"].toBool() && ctx->needs_input_grad(2)) {
      gc = g.sum_to_size(ctx->saved_data["c_sizes"].toIntVector());
    }
    return {ga, gb, gc, torch::Tensor()};
  }
};

}  // namespace

void sgemm(char transa, char transb, int64_t m, int64_t n, int64_t k, float alpha, const float* a, int64_t lda,
           const float* b, int64_t ldb, float beta, float* c, int64_t ldc) {
  if (geometry::kernelPath() == geometry::KernelPath::kReference) {
    // LibTorch's mm on views of the buffers: op(x) stored row-major with row stride ld.
    const auto view = [](const float* x, char trans, int64_t rows, int64_t cols, int64_t ld) {
      const bool t = trans == 'T' || trans == 't';
      const torch::Tensor stored =
          torch::from_blob(const_cast<float*>(x), {t ? cols : rows, t ? rows : cols}, {ld, 1}, torch::kFloat32);
      return t ? stored.t() : stored;
    };
    torch::Tensor out = torch::from_blob(c, {m, n}, {ldc, 1}, torch::kFloat32);
    if (beta == 0.0f) {
      out.zero_();  // c may hold anything, NaN included
    } else if (beta != 1.0f) {
      out.mul_(beta);
    }
    out.addmm_(view(a, transa, m, k, lda), view(b, transb, k, n, ldb), 1.0, alpha);
    return;
  }
  const dnnl_status_t status = dnnl_sgemm(transa, transb, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc);
  TORCH_CHECK(status == dnnl_success, "gemm: oneDNN sgemm failed with status ", static_cast<int>(status));
}

torch::Tensor gemm(const torch::Tensor& a, const torch::Tensor& b, const torch::Tensor& c) {
  TORCH_CHECK(a.dim() == 2 && b.dim() == 2 && a.size(1) == b.size(0), "gemm: cannot multiply ", a.sizes(), " by ",
              b.sizes());
  if (c.defined()) {
    const bool bias = c.dim() == 1 && c.size(0) == b.size(1);
    const bool matrix = c.dim() == 2 && (c.size(0) == a.size(0) || c.size(0) == 1) && c.size(1) == b.size(1);
    TORCH_CHECK(bias || matrix, "gemm: the added term must be [", a.size(0), ", ", b.size(1), "], [1, ", b.size(1),
                "] or [", b.size(1), "], got ", c.sizes());
  }
  const bool fast = a.scalar_type() == torch::kFloat32 && b.scalar_type() == torch::kFloat32 &&
                    (!c.defined() || c.scalar_type() == torch::kFloat32) && a.device().is_cpu() &&
                    b.device().is_cpu() && geometry::kernelPath() == geometry::KernelPath::kFast;
  if (!fast) return c.defined() ? torch::addmm(c, a, b) : torch::mm(a, b);
  return GemmFunction::apply(a, b, c.defined() ? c : torch::empty({0}, a.options()), c.defined());
}

torch::Tensor linear(const torch::nn::Linear& layer, const torch::Tensor& x) {
  TORCH_CHECK(x.dim() == 2, "linear: x must be [n, ", layer->weight.size(1), "], got ", x.sizes());
  return gemm(x, layer->weight.t(), layer->bias);
}

torch::Tensor sequential(torch::nn::Sequential layers, torch::Tensor x) {
  for (auto& module : *layers) {
    if (const auto* l = module.ptr()->as<torch::nn::Linear>(); l != nullptr && x.dim() == 2) {
      x = gemm(x, l->weight.t(), l->bias);
    } else {
      x = module.forward(x);
    }
  }
  return x;
}

}  // namespace meshattn::nn
