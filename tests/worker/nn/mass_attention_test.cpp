#include "worker/nn/mass_attention.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cstdio>

#include "tests/test_meshes.h"
#include "worker/geometry/icosphere.h"
#include "worker/geometry/operator_set.h"
#include "worker/nn/mesh_tensors.h"

namespace meshattn::nn {
namespace {

torch::Tensor toTensor(const Eigen::Ref<const Eigen::MatrixXd>& m) { return nn::toTensor(m, torch::kFloat64); }

struct SampledSurface {
  torch::Tensor points;  // [N, 3]
  torch::Tensor mass;    // [N]
};

SampledSurface sample(const geometry::SurfaceMesh& mesh) {
  const geometry::OperatorSet ops = testing::basicOperators(mesh);
  return {toTensor(mesh.V), toTensor(ops.M).squeeze(1)};
}

// q, k and v as fixed smooth functions of position (the "features" of a surface point).
torch::Tensor features(const torch::Tensor& p, int which) {
  const auto x = p.select(1, 0), y = p.select(1, 1), z = p.select(1, 2);
  if (which == 0) return torch::stack({2 * x, 2 * y, 2 * z, x * y}, 1).unsqueeze(0);
  if (which == 1) return torch::stack({x, -y, 2 * z, x * z}, 1).unsqueeze(0);
  return torch::stack({torch::sin(3 * x), z * z, y}, 1).unsqueeze(0);
}

// Attention from fixed query points to the keys of a sampled surface.
torch::Tensor attend(const torch::Tensor& queries, const SampledSurface& s, bool naive) {
  const auto bias = naive ? torch::zeros_like(s.mass) : massBias(s.mass);
  return chunkedAttention(features(queries, 0), features(s.points, 1), features(s.points, 2), bias, 1.0);
}

TEST(MassAttention, TriangulationAgnosticWhereNaiveAttentionIsNot) {
  // The same sphere under a uniform triangulation (icosphere) and a strongly varying one (a
  // latitude-longitude grid, dense at the poles); queries at fixed points.
  const torch::Tensor queries = toTensor(geometry::icosphere(2).V);
  std::vector<double> mass_err, naive_err;
  for (const auto& [level, rings] : std::vector<std::pair<int, int>>{{3, 24}, {5, 96}}) {
    const SampledSurface uniform = sample(geometry::icosphere(level));
    const SampledSurface varying = sample(testing::uvSphere(rings, 2 * rings));
    mass_err.push_back((attend(queries, uniform, false) - attend(queries, varying, false)).abs().max().item<double>());
    naive_err.push_back((attend(queries, uniform, true) - attend(queries, varying, true)).abs().max().item<double>());
    std::printf("resolution %d: mass-weighted %.2e, naive %.2e\n", level, mass_err.back(), naive_err.back());
  }
  EXPECT_LT(mass_err[1], 0.25 * mass_err[0]);  // shrinks with refinement
  EXPECT_LT(mass_err[1], 2e-3);
  EXPECT_GT(naive_err[1], 0.05);  // the pole density biases naive attention
  EXPECT_GT(naive_err[1], 20 * mass_err[1]);
}

TEST(MassAttention, ModuleShapesResidualAndHeads) {
  torch::manual_seed(0);
  MassAttention attention(MassAttentionOptions(12).heads(3));
  const auto x = torch::randn({40, 12}), mass = torch::rand({40});
  // Output projection starts at zero: the layer starts as the identity.
  EXPECT_TRUE(torch::equal(attention(x, mass), x));
  torch::nn::init::normal_(attention->output->weight);
  const auto y = attention(x, mass);
  EXPECT_EQ(y.sizes(), x.sizes());
  EXPECT_FALSE(torch::allclose(y, x));
  // Gradients reach every projection.
  y.pow(2).sum().backward();
  for (const auto& p : attention->parameters()) {
    ASSERT_TRUE(p.grad().defined());
    EXPECT_GT(p.grad().abs().sum().item<float>(), 0.0f);
  }
}

TEST(MassAttention, AttentionWidthOtherThanTheChannelsMatchesTheFormula) {
  // C = 6 channels in and out, W = 8 attention channels over 2 heads (d = 4):
  //   f = x + W_o concat_h softmax_j(<q_i, k_j> / sqrt(d) + log(m_j + 1e-8)) v_j + b_o
  torch::manual_seed(3);
  MassAttention attention(MassAttentionOptions(6).width(8).heads(2));
  EXPECT_EQ(attention->query->weight.sizes(), (std::vector<int64_t>{8, 6}));
  EXPECT_EQ(attention->output->weight.sizes(), (std::vector<int64_t>{6, 8}));
  torch::nn::init::normal_(attention->output->weight);
  torch::nn::init::normal_(attention->output->bias);
  const auto x = torch::randn({25, 6}), mass = torch::rand({25}) + 0.1;
  torch::NoGradGuard no_grad;
  const auto q = torch::matmul(x, attention->query->weight.t()), k = torch::matmul(x, attention->key->weight.t()),
             v = torch::matmul(x, attention->value->weight.t());
  std::vector<torch::Tensor> heads;
  for (int64_t h = 0; h < 2; ++h) {
    const auto cols = torch::indexing::Slice(4 * h, 4 * h + 4);
    const auto logits =
        torch::matmul(q.index({torch::indexing::Slice(), cols}), k.index({torch::indexing::Slice(), cols}).t()) / 2.0 +
        torch::log(mass + 1e-8).unsqueeze(0);
    heads.push_back(torch::matmul(torch::softmax(logits, 1), v.index({torch::indexing::Slice(), cols})));
  }
  const auto want = x + torch::matmul(torch::cat(heads, 1), attention->output->weight.t()) + attention->output->bias;
  EXPECT_TRUE(torch::allclose(attention(x, mass), want, 1e-4, 1e-5));
}

TEST(MassAttention, NormalizedLayerProjectsTheLayerNormOfItsInput) {
  // Pre-norm: f = x + attention branch of LayerNorm(x). The branch is then blind to a per-vertex
  // affine change of the features (x_i -> a_i x_i + b_i, a_i > 0), while the skip path keeps x.
  torch::manual_seed(7);
  MassAttention attention(MassAttentionOptions(6).width(8).heads(2).normalize(true));
  MassAttention plain(MassAttentionOptions(6).width(8).heads(2));
  ASSERT_TRUE(attention->norm);
  EXPECT_FALSE(plain->norm);
  EXPECT_EQ(attention->parameters().size(), plain->parameters().size() + 2);  // LayerNorm's gain and bias
  torch::nn::init::normal_(attention->output->weight);
  torch::nn::init::normal_(attention->norm->weight);
  torch::nn::init::normal_(attention->norm->bias);
  torch::NoGradGuard no_grad;
  for (const char* name : {"query", "key", "value", "output"})
    plain->named_parameters()[std::string(name) + ".weight"].copy_(
        attention->named_parameters()[std::string(name) + ".weight"]);
  plain->output->bias.copy_(attention->output->bias);
  const auto x = torch::randn({30, 6}), mass = torch::rand({30}) + 0.1;
  const auto scale = torch::rand({30, 1}) * 4 + 0.5, shift = torch::randn({30, 1}) * 3;
  const auto y = attention(x, mass), branch = y - x;
  const auto x2 = scale * x + shift;
  EXPECT_TRUE(torch::allclose(attention(x2, mass) - x2, branch, 1e-4, 1e-5));
  // The branch is the plain layer's branch on LayerNorm(x).
  const auto normalized = attention->norm(x);
  EXPECT_TRUE(torch::allclose(plain(normalized, mass) - normalized, branch, 1e-4, 1e-5));
  EXPECT_FALSE(torch::allclose(plain(x, mass) - x, branch, 1e-2, 1e-2));
}

TEST(MassAttention, SaveAndLoadGiveIdenticalOutputs) {
  torch::manual_seed(5);
  MassAttention a(MassAttentionOptions(8).heads(2));
  torch::nn::init::normal_(a->output->weight);
  const std::string path = "/tmp/meshattn_mass_attention_" + std::to_string(::getpid()) + ".pt";
  torch::save(a, path);
  MassAttention b(MassAttentionOptions(8).heads(2));
  torch::load(b, path);
  std::remove(path.c_str());
  const auto x = torch::randn({30, 8}), mass = torch::rand({30});
  torch::NoGradGuard no_grad;
  EXPECT_TRUE(torch::equal(a(x, mass), b(x, mass)));
}

TEST(MassAttention, BadConfigAndInputsAreRefused) {
  EXPECT_THROW(MassAttention(MassAttentionOptions(10).heads(3)), c10::Error);
  EXPECT_THROW(MassAttention(MassAttentionOptions(0)), c10::Error);
  EXPECT_THROW(MassAttention(MassAttentionOptions(12).width(10).heads(3)), c10::Error);
  EXPECT_THROW(MassAttention(MassAttentionOptions(12).width(-4)), c10::Error);
  MassAttention a(MassAttentionOptions(4));
  EXPECT_THROW(a(torch::randn({5, 3}), torch::rand({5})), c10::Error);
  EXPECT_THROW(a(torch::randn({5, 4}), torch::rand({6})), c10::Error);
}

}  // namespace
}  // namespace meshattn::nn
