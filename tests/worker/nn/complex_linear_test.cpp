#include "worker/nn/complex_linear.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

namespace meshattn::nn {
namespace {

TEST(ComplexLinear, PackComplexViewsTheHalvesOfOneTensorAndCopiesOtherwise) {
  const auto z = torch::randn({7, 10});
  const auto re = z.narrow(1, 0, 5), im = z.narrow(1, 5, 5);
  {
    torch::NoGradGuard no_grad;
    const auto packed = packComplex(re, im);
    EXPECT_EQ(packed.data_ptr(), z.data_ptr());  // no copy
    EXPECT_TRUE(torch::equal(packed, z));
    // Halves in the other order, or of different tensors, are copied into [re | im].
    const auto swapped = packComplex(im, re);
    EXPECT_NE(swapped.data_ptr(), z.data_ptr());
    EXPECT_TRUE(torch::equal(swapped, torch::cat({im, re}, 1)));
  }
  // Building a graph, re and im stay separate inputs: always a copy.
  EXPECT_NE(packComplex(re, im).data_ptr(), z.data_ptr());
  EXPECT_TRUE(torch::equal(packComplex(re, im), z));
}

// Inference writes into packed halves in place, modulating with lanes.h's functions; training
// builds the graph with torch's. Same numbers: 20 channels are one 16-lane group and a scalar
// tail, and phases beyond the vector sine's range (1e4 on the first 16 channels in the second
// pass) take the library's functions.
TEST(ComplexLinear, InferenceEqualsTheGraphBuildingForward) {
  torch::manual_seed(3);
  ComplexMlp mlp(ComplexMlpOptions(20, 4).hidden(24).layers(3).modulation_in(5));
  {
    // Move the modulation off its identity start so that the rotation and the scale are exercised.
    torch::NoGradGuard no_grad;
    for (auto& p : mlp->parameters()) p.add_(0.5 * torch::randn_like(p));
  }
  const auto re = torch::randn({40, 20}), im = torch::randn({40, 20}), invariant = torch::randn({40, 5});
  for (int pass = 0; pass < 2; ++pass) {
    if (pass == 1) {
      torch::NoGradGuard no_grad;
      mlp->modulation[2]->as<torch::nn::Linear>()->bias.narrow(0, 0, 16).add_(1e4);
    }
    const auto [train_re, train_im] = mlp->forward(re, im, invariant);
    EXPECT_TRUE(train_re.requires_grad());
    torch::NoGradGuard no_grad;
    const auto [infer_re, infer_im] = mlp->forward(re, im, invariant);
    const double scale = train_re.abs().max().item<double>() + train_im.abs().max().item<double>();
    EXPECT_LT((infer_re - train_re).abs().max().item<double>(), 2e-6 * scale) << pass;
    EXPECT_LT((infer_im - train_im).abs().max().item<double>(), 2e-6 * scale) << pass;
    EXPECT_GT(scale, 0.1);
  }
}

}  // namespace
}  // namespace meshattn::nn
