#include "worker/nn/cross_attention.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

namespace meshattn::nn {
namespace {

TEST(CrossAttention, ShapesIdentityStartAndTokenGradients) {
  torch::manual_seed(0);
  PoseTokens tokens(PoseTokensOptions(/*joints=*/5, /*token_channels=*/16));
  CrossAttention cross(CrossAttentionOptions(/*channels=*/8, /*token_channels=*/16).width(32).heads(4));
  const auto x = torch::randn({20, 8});
  const auto pose = torch::randn({15}, torch::requires_grad());
  EXPECT_TRUE(torch::equal(cross(x, tokens(pose)), x));  // zero-initialised output projection
  torch::nn::init::normal_(cross->output->weight);
  const auto y = cross(x, tokens(pose));
  EXPECT_EQ(y.sizes(), x.sizes());
  y.sum().backward();
  EXPECT_GT(pose.grad().abs().sum().item<float>(), 0.0f);  // the output depends on the pose
}

TEST(CrossAttention, OutputIsAConvexCombinationOfTokenValues) {
  // Without the residual and with identity projections, each output row lies in the convex hull
  // of the token values: every coordinate is between the tokens' minimum and maximum.
  CrossAttention cross(CrossAttentionOptions(4, 4).width(4).residual(false));
  torch::NoGradGuard no_grad;
  for (auto* l : {&cross->query, &cross->key, &cross->value, &cross->output}) (*l)->weight.copy_(torch::eye(4));
  cross->output->bias.zero_();
  const auto tokens = torch::randn({6, 4});
  const auto y = cross(torch::randn({50, 4}), tokens);
  const auto lo = std::get<0>(tokens.min(0)), hi = std::get<0>(tokens.max(0));
  EXPECT_TRUE((y >= lo - 1e-6).all().item<bool>());
  EXPECT_TRUE((y <= hi + 1e-6).all().item<bool>());
}

TEST(CrossAttention, BadInputsAreRefused) {
  PoseTokens tokens(PoseTokensOptions(3, 8));
  try {
    tokens(torch::randn({8}));
    FAIL();
  } catch (const c10::Error& e) {
    EXPECT_NE(std::string(e.what()).find("pose must have 9 values (3 joints x 3)"), std::string::npos);
  }
  CrossAttention cross(CrossAttentionOptions(4, 8));
  EXPECT_THROW(cross(torch::randn({5, 4}), torch::randn({0, 8})), c10::Error);
  EXPECT_THROW(cross(torch::randn({5, 3}), torch::randn({2, 8})), c10::Error);
  EXPECT_THROW(CrossAttention(CrossAttentionOptions(4, 8).width(30).heads(4)), c10::Error);
}

}  // namespace
}  // namespace meshattn::nn
