#include "worker/nn/complex_linear.h"

#include <ATen/Parallel.h>
#include <torch/torch.h>

#include <cmath>

#include "worker/geometry/kernel_path.h"
#include "worker/nn/gemm.h"
#include "worker/nn/lanes.h"

namespace meshattn::nn {

namespace {

// Whether re and im are the two halves of one row-major [F, 2C] tensor and no graph is being
// built (autograd tracks re and im separately, so only inference may treat them as one).
bool packedHalves(const torch::Tensor& re, const torch::Tensor& im) {
  return !torch::GradMode::is_enabled() && re.dim() == 2 && re.sizes() == im.sizes() &&
         re.scalar_type() == im.scalar_type() && re.stride(1) == 1 && im.stride(1) == 1 &&
         re.stride(0) == 2 * re.size(1) && im.stride(0) == re.stride(0) && re.storage().is_alias_of(im.storage()) &&
         im.storage_offset() == re.storage_offset() + re.size(1);
}

}  // namespace

torch::Tensor packComplex(const torch::Tensor& re, const torch::Tensor& im) {
  if (packedHalves(re, im)) {
    return re.as_strided({re.size(0), 2 * re.size(1)}, {re.stride(0), 1});
  }
  return torch::cat({re, im}, 1);
}

ComplexLinearImpl::ComplexLinearImpl(int64_t in, int64_t out) {
  TORCH_CHECK(in > 0 && out > 0, "ComplexLinear: sizes must be positive");
  const double std = 1.0 / std::sqrt(2.0 * in);
  weight_re = register_parameter("weight_re", torch::randn({out, in}) * std);
  weight_im = register_parameter("weight_im", torch::randn({out, in}) * std);
}

ComplexPair ComplexLinearImpl::forward(const torch::Tensor& re, const torch::Tensor& im) {
  // One GEMM with the real form of W: [re im] [[Wr^T Wi^T] [-Wi^T Wr^T]] = [re' im'], which runs
  // faster than four GEMMs of a quarter the size.
  const torch::Tensor real_form =
      torch::cat({torch::cat({weight_re.t(), weight_im.t()}, 1), torch::cat({-weight_im.t(), weight_re.t()}, 1)}, 0);
  const torch::Tensor out = gemm(packComplex(re, im), real_form);
  const int64_t n = weight_re.size(0);
  return {out.narrow(1, 0, n), out.narrow(1, n, n)};
}

namespace {

// z = (re + i im) e^{i phase} (softplus(raw + ln(e - 1)) + 1e-8) for rows [begin, end), into the
// halves of z ([F, 2C], row-major): the modulation of the graph-building path below in one pass,
// with lanes.h's sine, cosine and softplus. re, im, phase and raw are row-strided (unit stride
// along C); a lane group with a phase beyond sinCos's range takes the library's functions.
__attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default"))) void modulateRows(
    const float* re, const float* im, int64_t ld_in, const float* phase, const float* raw, int64_t ld_mod, int64_t c,
    int64_t begin, int64_t end, float* z) {
  const float shift = static_cast<float>(std::log(std::exp(1.0) - 1.0));
  const int64_t vector_end = c - c % kLanes;
  auto scalar = [&](const float* zr_in, const float* zi_in, const float* p, const float* q, float* zr, float* zi,
                    int64_t k) {
    const float x = q[k] + shift;
    const float scale = (x > 20.0f ? x : std::log1p(std::exp(x))) + 1e-8f;
    const float cs = std::cos(p[k]) * scale, sn = std::sin(p[k]) * scale;
    zr[k] = zr_in[k] * cs - zi_in[k] * sn;
    zi[k] = zr_in[k] * sn + zi_in[k] * cs;
  };
  for (int64_t i = begin; i < end; ++i) {
    const float *r = re + i * ld_in, *m = im + i * ld_in, *p = phase + i * ld_mod, *q = raw + i * ld_mod;
    float* zr = z + i * 2 * c;
    float* zi = zr + c;
    for (int64_t k = 0; k < vector_end; k += kLanes) {
      Lanes angle, scale, a, b;
      loadLanes(angle, p + k);
      const Lanes magnitude = (Lanes)((LaneBits)angle & 0x7fffffff);
      bool in_range = true;
      for (int64_t l = 0; l < kLanes; ++l) in_range = in_range && magnitude[l] <= 8192.0f;
      if (!in_range) {
        for (int64_t l = k; l < k + kLanes; ++l) scalar(r, m, p, q, zr, zi, l);
        continue;
      }
      loadLanes(scale, q + k);
      scale += shift;
      softplusInPlace(scale);
      scale += 1e-8f;
      Lanes sn, cs;
      sinCos(angle, sn, cs);
      cs *= scale;
      sn *= scale;
      loadLanes(a, r + k);
      loadLanes(b, m + k);
      const Lanes out_re = a * cs - b * sn, out_im = a * sn + b * cs;
      storeLanes(zr + k, out_re);
      storeLanes(zi + k, out_im);
    }
    for (int64_t k = vector_end; k < c; ++k) scalar(r, m, p, q, zr, zi, k);
  }
}

// z = (re + i im) gelu(|z| + b) / |z|, |z| = sqrt(re^2 + im^2 + 1e-8), for rows [begin, end) of z
// ([F, 2C] row-major: re then im), in place: the gate of the graph-building path below in one
// pass, with lanes.h's GELU.
__attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default"))) void gateRows(float* z, const float* bias,
                                                                                            int64_t c, int64_t begin,
                                                                                            int64_t end) {
  const int64_t vector_end = c - c % kLanes;
  for (int64_t i = begin; i < end; ++i) {
    float* zr = z + i * 2 * c;
    float* zi = zr + c;
    for (int64_t k = 0; k < vector_end; k += kLanes) {
      Lanes a, b, shift;
      loadLanes(a, zr + k);
      loadLanes(b, zi + k);
      loadLanes(shift, bias + k);
      Lanes magnitude = a * a + b * b + 1e-8f;
      for (int64_t l = 0; l < kLanes; ++l) magnitude[l] = std::sqrt(magnitude[l]);
      Lanes g = magnitude + shift;
      geluInPlace(g);
      g /= magnitude;
      a *= g;
      b *= g;
      storeLanes(zr + k, a);
      storeLanes(zi + k, b);
    }
    for (int64_t k = vector_end; k < c; ++k) {
      const float magnitude = std::sqrt(zr[k] * zr[k] + zi[k] * zi[k] + 1e-8f), y = magnitude + bias[k];
      const float g = 0.5f * y * std::erfc(-y * 0.70710678118654752f) / magnitude;
      zr[k] *= g;
      zi[k] *= g;
    }
  }
}

// The gate after a hidden layer. Inference gates the layer's packed output in place.
ComplexPair gate(const torch::Tensor& re, const torch::Tensor& im, const torch::Tensor& bias) {
  const int64_t c = re.size(1);
  if (packedHalves(re, im) && re.scalar_type() == torch::kFloat32 && bias.scalar_type() == torch::kFloat32 &&
      bias.is_contiguous() && geometry::kernelPath() == geometry::KernelPath::kFast) {
    float* z = re.data_ptr<float>();
    const float* b = bias.data_ptr<float>();
    at::parallel_for(0, re.size(0), 256, [&](int64_t begin, int64_t end) { gateRows(z, b, c, begin, end); });
    return {re, im};
  }
  const torch::Tensor magnitude = torch::sqrt(re * re + im * im + 1e-8);
  const torch::Tensor g = torch::gelu(magnitude + bias) / magnitude;
  return {re * g, im * g};
}

// The modulation: mod [F, 2C] holds each channel's phase, then its raw log-scale.
ComplexPair modulate(const torch::Tensor& re, const torch::Tensor& im, const torch::Tensor& mod) {
  const int64_t c = re.size(1);
  const bool fused = !torch::GradMode::is_enabled() && re.scalar_type() == torch::kFloat32 &&
                     im.scalar_type() == torch::kFloat32 && mod.scalar_type() == torch::kFloat32 && re.stride(1) == 1 &&
                     im.stride(1) == 1 && im.stride(0) == re.stride(0) && mod.is_contiguous() &&
                     geometry::kernelPath() == geometry::KernelPath::kFast;
  if (fused) {
    const torch::Tensor z = torch::empty({re.size(0), 2 * c}, re.options());
    const float *r = re.data_ptr<float>(), *m = im.data_ptr<float>(), *p = mod.data_ptr<float>();
    float* out = z.data_ptr<float>();
    at::parallel_for(0, re.size(0), 256, [&](int64_t begin, int64_t end) {
      modulateRows(r, m, re.stride(0), p, p + c, 2 * c, c, begin, end, out);
    });
    return {z.narrow(1, 0, c), z.narrow(1, c, c)};
  }
  const auto chunks = mod.chunk(2, 1);
  // softplus(0) = ln 2: scale so that zero output means scale 1.
  const torch::Tensor scale = torch::softplus(chunks[1] + std::log(std::exp(1.0) - 1.0)) + 1e-8;
  const torch::Tensor cs = torch::cos(chunks[0]) * scale, sn = torch::sin(chunks[0]) * scale;
  return {re * cs - im * sn, re * sn + im * cs};  // (re + i im)(cs + i sn)
}

}  // namespace

ComplexMlpImpl::ComplexMlpImpl(const ComplexMlpOptions& options_) : options(options_) {
  TORCH_CHECK(options.layers() >= 1, "ComplexMlp: at least one layer");
  for (int64_t l = 0; l < options.layers(); ++l) {
    const int64_t in = l == 0 ? options.in() : options.hidden();
    const int64_t out = l + 1 == options.layers() ? options.out() : options.hidden();
    layers.push_back(register_module("layer" + std::to_string(l), ComplexLinear(in, out)));
    if (l + 1 < options.layers()) {
      magnitude_bias.push_back(register_parameter("magnitude_bias" + std::to_string(l), torch::zeros({out})));
    }
  }
  if (options.modulation_in() > 0) {
    // Phase and log-scale per input channel from invariant features; starts as the identity.
    modulation = register_module(
        "modulation", torch::nn::Sequential(torch::nn::Linear(options.modulation_in(), options.in()), torch::nn::GELU(),
                                            torch::nn::Linear(options.in(), 2 * options.in())));
    torch::NoGradGuard no_grad;
    auto last = modulation[2]->as<torch::nn::Linear>();
    last->weight.zero_();
    last->bias.zero_();
  }
}

ComplexPair ComplexMlpImpl::forward(torch::Tensor re, torch::Tensor im, const torch::Tensor& invariant) {
  if (modulation) {
    TORCH_CHECK(invariant.defined() && invariant.size(0) == re.size(0), "ComplexMlp: modulation needs [", re.size(0),
                ", ", options.modulation_in(), "] invariant features");
    std::tie(re, im) = modulate(re, im, sequential(modulation, invariant));
  }
  for (size_t l = 0; l < layers.size(); ++l) {
    std::tie(re, im) = layers[l]->forward(re, im);
    if (l + 1 < layers.size()) std::tie(re, im) = gate(re, im, magnitude_bias[l]);
  }
  return {re, im};
}

}  // namespace meshattn::nn
