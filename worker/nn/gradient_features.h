// DiffusionNet's gradient features, fused:
//
//   f = tanh(Re(conj(grad u) . grad(u A^T)))    per vertex and channel, A = A_re + i A_im complex [C, C]
//
// grad = (grad_x, grad_y) are the V x V vertex gradient operators, each vertex in its own tangent
// frame, so a vertex's gradient is the complex number grad_x u + i grad_y u. The gradient acts on
// vertices and A on channels, so they commute: the caller applies A to u's channels (in the
// spectral basis, where that is cheap) and hands over
//
//   q = [u, u A_re^T, u A_im^T]: [V, 3C] float32
//
// One pass over the rows of grad_x and grad_y then gives, for each vertex,
//   z = grad u, w = grad(u A_re^T) + i grad(u A_im^T) rotated into A z, f = tanh(z_x w_x + z_y w_y)
// without materialising the [V, 3C] gradients. Differentiable in q (the backward pass uses the
// transposed operators). Returns f: [V, C] float32.
#pragma once

#include <torch/types.h>

#include "worker/nn/mesh_tensors.h"

namespace meshattn::nn {

torch::Tensor gradientFeatures(const MeshTensors& mesh, const torch::Tensor& q);

}  // namespace meshattn::nn
