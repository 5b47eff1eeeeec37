#include "worker/nn/attention_kernel.h"

#include <ATen/Parallel.h>
#include <torch/autograd.h>
#include <torch/torch.h>

#include <limits>
#include <vector>

#include "worker/geometry/kernel_path.h"
#include "worker/nn/fused_attention.h"
#include "worker/nn/register_tile_attention.h"

namespace meshattn::nn {
namespace {

using torch::indexing::Slice;

void checkInputs(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v, const torch::Tensor& bias) {
  TORCH_CHECK(q.dim() == 3 && k.dim() == 3 && v.dim() == 3, "attention: q, k, v must be [H, N, D], got ", q.sizes(),
              ", ", k.sizes(), ", ", v.sizes());
  TORCH_CHECK(q.size(0) == k.size(0) && k.size(0) == v.size(0), "attention: head counts differ: ", q.size(0), ", ",
              k.size(0), ", ", v.size(0));
  TORCH_CHECK(q.size(2) == k.size(2), "attention: q has ", q.size(2), " channels per head, k has ", k.size(2));
  TORCH_CHECK(k.size(1) == v.size(1), "attention: k has ", k.size(1), " keys, v has ", v.size(1));
  TORCH_CHECK(bias.dim() == 1 && bias.size(0) == k.size(1), "attention: bias must be [", k.size(1), "], got ",
              bias.sizes());
  TORCH_CHECK(q.scalar_type() == k.scalar_type() && k.scalar_type() == v.scalar_type(),
              "attention: q, k, v must share a dtype");
  TORCH_CHECK(k.size(1) > 0, "attention: there are no keys");
  TORCH_CHECK(torch::isfinite(bias).all().item<bool>(), "attention: the bias must be finite");
}

// Which code computes a call: chunkedAttention resolves the options, the dtype, the CPU and the
// process's kernel path into one of these once.
enum class Path : int64_t { kRegisterTiles, kSgemmTiles, kReference };

Path pathFor(const AttentionOptions& options, torch::ScalarType dtype, int64_t d, int64_t dv) {
  static const bool registers = fused::registers::supported();
  TORCH_CHECK(options.kernel != AttentionKernel::kFusedRegisters || registers,
              "attention: register tiles need AVX-512 (x86-64-v4), which this CPU does not have");
  if (options.kernel == AttentionKernel::kReference || dtype != torch::kFloat32 ||
      geometry::kernelPath() != geometry::KernelPath::kFast) {
    return Path::kReference;
  }
  // Register tiles beat sgemm tiles where the tile products are thin (measured in
  // `meshattn-bench attention`, which times both); from 32 channels a head sgemm's are faster.
  const bool narrow = d <= 16 && dv <= 16;
  if (options.kernel == AttentionKernel::kFusedRegisters ||
      (options.kernel == AttentionKernel::kFused && registers && narrow)) {
    return Path::kRegisterTiles;
  }
  return Path::kSgemmTiles;
}

// The tile sizes options ask for, or the kernel's defaults.
struct Tiles {
  int64_t query, key;
};

Tiles tilesOf(const AttentionOptions& options, bool fused) {
  return {options.query_tile > 0 ? options.query_tile : (fused ? 128 : 1024),
          options.key_tile > 0 ? options.key_tile : (fused ? 256 : 4096)};
}

fused::Forward referenceForward(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                                const torch::Tensor& bias, double scale, const Tiles& tiles) {
  const int64_t H = q.size(0), Nq = q.size(1), Nk = k.size(1), Dv = v.size(2);
  torch::Tensor out = torch::empty({H, Nq, Dv}, q.options());
  torch::Tensor lse = torch::empty({H, Nq}, q.options());
  const int64_t tq = std::max<int64_t>(1, tiles.query), tk = std::max<int64_t>(1, tiles.key);
  const int64_t q_tiles = (Nq + tq - 1) / tq;
  const torch::Tensor b = bias.to(q.scalar_type()).contiguous();
  // One work item per (head, query tile).
  at::parallel_for(0, H * q_tiles, 1, [&](int64_t begin, int64_t end) {
    torch::NoGradGuard no_grad;  // grad mode is thread-local: the pool's threads must be told too
    for (int64_t item = begin; item < end; ++item) {
      const int64_t h = item / q_tiles, q0 = (item % q_tiles) * tq, q1 = std::min(Nq, q0 + tq);
      const torch::Tensor qi = q[h].narrow(0, q0, q1 - q0);
      torch::Tensor m = torch::full({q1 - q0, 1}, -std::numeric_limits<double>::infinity(), q.options());
      torch::Tensor l = torch::zeros({q1 - q0, 1}, q.options());
      torch::Tensor acc = torch::zeros({q1 - q0, Dv}, q.options());
      torch::Tensor s = torch::empty({q1 - q0, std::min(tk, Nk)}, q.options());
      for (int64_t k0 = 0; k0 < Nk; k0 += tk) {
        const int64_t k1 = std::min(Nk, k0 + tk);
        torch::Tensor sj = s.narrow(1, 0, k1 - k0);
        // s = bias + scale * q k^T
        torch::addmm_out(sj, b.narrow(0, k0, k1 - k0).unsqueeze(0), qi, k[h].narrow(0, k0, k1 - k0).t(), 1.0, scale);
        const torch::Tensor m_new = torch::maximum(m, std::get<0>(sj.max(1, /*keepdim=*/true)));
        sj.sub_(m_new).exp_();
        const torch::Tensor alpha = (m - m_new).exp_();
        l.mul_(alpha).add_(sj.sum(1, /*keepdim=*/true));
        acc.mul_(alpha).addmm_(sj, v[h].narrow(0, k0, k1 - k0));
        m = m_new;
      }
      out[h].narrow(0, q0, q1 - q0).copy_(acc.div_(l));
      lse[h].narrow(0, q0, q1 - q0).copy_((m + l.log()).squeeze(1));
    }
  });
  return {out, lse};
}

fused::Gradients referenceBackward(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                                   const torch::Tensor& bias, double scale, const Tiles& tiles,
                                   const torch::Tensor& out, const torch::Tensor& lse, const torch::Tensor& dout_in) {
  const int64_t tq = tiles.query, tk = tiles.key;
  const torch::Tensor dout = dout_in.contiguous();
  const int64_t H = q.size(0), Nq = q.size(1), Nk = k.size(1);
  const torch::Tensor b = bias.to(q.scalar_type()).contiguous();
  const torch::Tensor delta = (dout * out).sum(2);  // [H, Nq]
  torch::Tensor dq = torch::zeros_like(q);
  // dK and dV: one accumulator per thread, summed at the end (linear memory, no races).
  const int threads = at::get_num_threads();
  std::vector<torch::Tensor> dk_parts(threads), dv_parts(threads);
  for (int t = 0; t < threads; ++t) {
    dk_parts[t] = torch::zeros_like(k);
    dv_parts[t] = torch::zeros_like(v);
  }
  const int64_t q_tiles = (Nq + tq - 1) / tq;
  at::parallel_for(0, H * q_tiles, 1, [&](int64_t begin, int64_t end) {
    torch::NoGradGuard no_grad;
    const int t = at::get_thread_num();
    torch::Tensor& dk = dk_parts[t];
    torch::Tensor& dv = dv_parts[t];
    for (int64_t item = begin; item < end; ++item) {
      const int64_t h = item / q_tiles, q0 = (item % q_tiles) * tq, q1 = std::min(Nq, q0 + tq);
      const torch::Tensor qi = q[h].narrow(0, q0, q1 - q0);
      const torch::Tensor doi = dout[h].narrow(0, q0, q1 - q0);
      const torch::Tensor lsei = lse[h].narrow(0, q0, q1 - q0).unsqueeze(1);
      const torch::Tensor di = delta[h].narrow(0, q0, q1 - q0).unsqueeze(1);
      torch::Tensor dqi = dq[h].narrow(0, q0, q1 - q0);
      for (int64_t k0 = 0; k0 < Nk; k0 += tk) {
        const int64_t k1 = std::min(Nk, k0 + tk);
        const torch::Tensor kj = k[h].narrow(0, k0, k1 - k0), vj = v[h].narrow(0, k0, k1 - k0);
        // p = exp(s - lse)
        torch::Tensor p = torch::addmm(b.narrow(0, k0, k1 - k0).unsqueeze(0), qi, kj.t(), 1.0, scale);
        p.sub_(lsei).exp_();
        dv[h].narrow(0, k0, k1 - k0).addmm_(p.t(), doi);
        // dS = p * (dO V^T - delta)
        torch::Tensor ds = torch::mm(doi, vj.t());
        ds.sub_(di).mul_(p);
        dqi.addmm_(ds, kj, 1.0, scale);
        dk[h].narrow(0, k0, k1 - k0).addmm_(ds.t(), qi, 1.0, scale);
      }
    }
  });
  torch::Tensor dk = dk_parts[0], dv = dv_parts[0];
  for (int t = 1; t < threads; ++t) {
    dk.add_(dk_parts[t]);
    dv.add_(dv_parts[t]);
  }
  return {dq, dk, dv};
}

class ChunkedAttentionFunction : public torch::autograd::Function<ChunkedAttentionFunction> {
 public:
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& q, const torch::Tensor& k,
                               const torch::Tensor& v, const torch::Tensor& bias, double scale, int64_t path_code,
                               int64_t tile_q, int64_t tile_k) {
    const Path path = static_cast<Path>(path_code);
    const float scale_f = static_cast<float>(scale);
    // The fused kernels read any unit-stride head views in place; the reference needs contiguous ones.
    auto prepared = [&](const torch::Tensor& t) {
      return path != Path::kReference && fused::readable(t) ? t : t.contiguous();
    };
    const torch::Tensor qs = prepared(q), ks = prepared(k), vs = prepared(v), b = bias.to(q.scalar_type()).contiguous();
    const fused::Forward r = path == Path::kRegisterTiles
                                 ? fused::registers::forward(qs, ks, vs, b, scale_f, tile_q, tile_k)
                             : path == Path::kSgemmTiles ? fused::forward(qs, ks, vs, b, scale_f, tile_q, tile_k)
                                                         : referenceForward(qs, ks, vs, b, scale, {tile_q, tile_k});
    ctx->save_for_backward({qs, ks, vs, b, r.out, r.lse});
    ctx->saved_data["scale"] = scale;
    ctx->saved_data["path"] = path_code;
    ctx->saved_data["tile_q"] = tile_q;
    ctx->saved_data["tile_k"] = tile_k;
    return r.out;
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grads) {
    const auto saved = ctx->get_saved_variables();
    const torch::Tensor &q = saved[0], &k = saved[1], &v = saved[2], &bias = saved[3], &out = saved[4], &lse = saved[5];
    const double scale = ctx->saved_data["scale"].toDouble();
    const float scale_f = static_cast<float>(scale);
    const int64_t tq = ctx->saved_data["tile_q"].toInt(), tk = ctx->saved_data["tile_k"].toInt();
    const Path path = static_cast<Path>(ctx->saved_data["path"].toInt());
    const fused::Gradients g =
        path == Path::kRegisterTiles ? fused::registers::backward(q, k, v, bias, scale_f, tq, tk, out, lse, grads[0])
        : path == Path::kSgemmTiles  ? fused::backward(q, k, v, bias, scale_f, tq, tk, out, lse, grads[0])
                                     : referenceBackward(q, k, v, bias, scale, {tq, tk}, out, lse, grads[0]);
    return {g.dq, g.dk, g.dv, torch::Tensor(), torch::Tensor(), torch::Tensor(), torch::Tensor(), torch::Tensor()};
  }
};

}  // namespace

torch::Tensor chunkedAttention(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                               const torch::Tensor& bias, double scale, const AttentionOptions& options) {
  checkInputs(q, k, v, bias);
  TORCH_CHECK(options.query_tile >= 0 && options.key_tile >= 0,
              "attention: tile sizes must be positive (or 0 for the kernel's defaults), got ", options.query_tile,
              " x ", options.key_tile);
  const Path path = q.device().is_cpu() ? pathFor(options, q.scalar_type(), q.size(2), v.size(2)) : Path::kReference;
  const bool fused = path != Path::kReference;
  const Tiles tiles = tilesOf(options, fused);
  return ChunkedAttentionFunction::apply(q, k, v, bias.detach(), scale, static_cast<int64_t>(path), tiles.query,
                                         tiles.key);
}

const char* attentionTiles(const AttentionOptions& options, torch::ScalarType dtype, int64_t d, int64_t dv) {
  switch (pathFor(options, dtype, d, dv)) {
    case Path::kRegisterTiles:
      return "registers";
    case Path::kSgemmTiles:
      return "sgemm";
    case Path::kReference:
      break;
  }
  return "reference";
}

torch::Tensor denseAttention(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                             const torch::Tensor& bias, double scale) {
  checkInputs(q, k, v, bias);
  const torch::Tensor s = torch::matmul(q, k.transpose(1, 2)) * scale + bias.to(q.scalar_type()).view({1, 1, -1});
  return torch::matmul(torch::softmax(s, -1), v);
}

torch::Tensor massBias(const torch::Tensor& mass) {
  TORCH_CHECK(mass.dim() == 1, "mass must be [N], got ", mass.sizes());
  TORCH_CHECK((mass >= 0).all().item<bool>(), "mass must be non-negative");
  return torch::log(mass + 1e-8);
}

}  // namespace meshattn::nn
