// Dense float32 matrix products for the networks, through oneDNN's sgemm.
//
//   gemm(a, b)     a b        a: [m, k], b: [k, n] float32 -> [m, n]
//   gemm(a, b, c)  a b + c    c: [m, n], [1, n] or [n] (a bias row), broadcast to [m, n]
//
// oneDNN (the libdnnl that LibTorch links) compiles its kernels at run time for the CPU's widest
// vector unit; LibTorch's own mm goes through OpenBLAS, whose kernel choice may be pinned to an
// older core type (OPENBLAS_CORETYPE), so at the shapes of the networks ([V, 128] x [128, 384] and
// the like) oneDNN's sgemm is the faster of the two.
// a and b may be transposed or row-strided views (no copy); anything else is made contiguous first.
// Differentiable in a, b and c; other dtypes and devices, and the reference path (kernel_path.h),
// take torch::mm / torch::addmm.
// Threads: OpenMP, the process's one thread budget (one thread when called inside a parallel region).
#pragma once

#include <torch/nn/modules/container/sequential.h>
#include <torch/nn/modules/linear.h>
#include <torch/types.h>

namespace meshattn::nn {

torch::Tensor gemm(const torch::Tensor& a, const torch::Tensor& b, const torch::Tensor& c = {});

// c = alpha op(a) op(b) + beta c on row-major float32 buffers, op(x) = x ('N') or x^T ('T'):
// op(a) [m, k], op(b) [k, n], c [m, n]; lda, ldb, ldc are the row strides of a, b, c as stored.
// The raw form for kernels that multiply tiles in place; throws c10::Error if oneDNN fails.
void sgemm(char transa, char transb, int64_t m, int64_t n, int64_t k, float alpha, const float* a, int64_t lda,
           const float* b, int64_t ldb, float beta, float* c, int64_t ldc);

// torch::nn::Linear's forward through gemm: x W^T + b. x: [n, in] -> [n, out].
torch::Tensor linear(const torch::nn::Linear& layer, const torch::Tensor& x);

// A Sequential's forward with its Linear layers through gemm and its other modules as they are.
torch::Tensor sequential(torch::nn::Sequential layers, torch::Tensor x);

}  // namespace meshattn::nn
