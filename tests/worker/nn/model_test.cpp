#include "worker/nn/model.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <omp.h>
#include <torch/torch.h>

#include <cstdio>
#include <cstring>
#include <fstream>

#include "tests/worker/nn/nn_test_meshes.h"
#include "worker/geometry/icosphere.h"
#include "worker/geometry/kernel_path.h"
#include "worker/nn/mass_attention.h"
#include "worker/nn/model_package.h"
#include "worker/nn/poisson_block.h"

namespace meshattn::nn {
namespace {

using ::testing::HasSubstr;

ModelConfig config(const std::string& json) {
  absl::StatusOr<ModelConfig> c = parseModelConfig(json);
  EXPECT_TRUE(c.ok()) << c.status();
  return *c;
}

TEST(ModelConfig, BadConfigsAreRefusedWithAMessage) {
  auto message = [](const std::string& json) { return std::string(parseModelConfig(json).status().message()); };
  EXPECT_THAT(message("{"), HasSubstr("not valid JSON"));
  EXPECT_THAT(message(R"({"backbone": "transformer"})"), HasSubstr("backbone 'transformer'"));
  EXPECT_THAT(message(R"({"blocks": 2, "self_attention_blocks": [2]})"),
              HasSubstr("after block 2 but the model has 2"));
  EXPECT_THAT(message(R"({"cross_attention_blocks": [0]})"), HasSubstr("needs pose_joints"));
  EXPECT_THAT(message(R"({"width": 10, "attention_heads": 3})"), HasSubstr("width 10 does not split into 3"));
  EXPECT_THAT(message(R"({"width": 12, "self_attention_width": 10, "attention_heads": 3})"),
              HasSubstr("self_attention_width 10 does not split into 3"));
  EXPECT_THAT(message(R"({"width": 12, "self_attention_width": -1})"), HasSubstr("self_attention_width must be"));
  EXPECT_THAT(message(R"({"self_attention_layers": 0})"), HasSubstr("self_attention_layers must be at least 1"));
  EXPECT_THAT(message(R"({"width": 12, "attention_heads": 3, "pose_joints": 2, "cross_attention_blocks": [0],
                          "cross_attention_width": 16})"),
              HasSubstr("cross_attention_width 16 does not split into 3"));
  EXPECT_THAT(message(R"({"widht": 10})"), HasSubstr("unknown field 'widht'"));
  EXPECT_THAT(message(R"({"width": "wide"})"), HasSubstr("field 'width'"));
  const ModelConfig c = config(R"({"backbone": "diffusionnet", "blocks": 3, "self_attention_blocks": [1]})");
  EXPECT_EQ(c.backbone, Backbone::kDiffusionNet);
  EXPECT_EQ(parseModelConfig(modelConfigToJson(c))->self_attention_blocks, std::vector<int64_t>{1});
  EXPECT_EQ(c.self_attention_width, 0);
  EXPECT_EQ(parseModelConfig(modelConfigToJson(config(R"({"self_attention_width": 96})")))->self_attention_width, 96);
  EXPECT_EQ(c.self_attention_layers, 1);
  EXPECT_EQ(parseModelConfig(modelConfigToJson(config(R"({"self_attention_layers": 3})")))->self_attention_layers, 3);
  EXPECT_FALSE(c.self_attention_norm);
  EXPECT_TRUE(parseModelConfig(modelConfigToJson(config(R"({"self_attention_norm": true})")))->self_attention_norm);
  EXPECT_THAT(message(R"({"self_attention_norm": 1})"), HasSubstr("field 'self_attention_norm'"));
}

TEST(Model, NjfHeadStartsAsTheIdentityMap) {
  // J = G V_in at initialisation, so the solve returns the input (centred per component).
  torch::manual_seed(0);
  const MeshTensors m = testing::meshTensors(testing::testMeshes()[2].mesh, 0);  // two components
  MeshModel model(config(R"({"blocks": 1, "width": 8, "head": "njf"})"));
  torch::NoGradGuard no_grad;
  const auto out = model->forward({{&m, m.positions, {}}})[0].values;
  // Expected: positions minus each octahedron's mass-weighted centroid.
  auto expected = m.positions.clone();
  for (int c = 0; c < 2; ++c) {
    const auto rows = torch::arange(6 * c, 6 * c + 6);
    const auto p = m.positions.index_select(0, rows), w = m.mass.index_select(0, rows).unsqueeze(1);
    expected.index_copy_(0, rows, p - (p * w).sum(0) / w.sum());
  }
  EXPECT_LT((out - expected).abs().max().item<float>(), 1e-4);
}

TEST(Model, StackedSelfAttentionLayersRunInOrderAfterTheirBlock) {
  // input -> block 0 -> block 1 -> SA 0 -> SA 1 -> head, written out by hand.
  torch::manual_seed(4);
  const MeshTensors m = testing::meshTensors(testing::testMeshes()[0].mesh);
  MeshModel model(config(R"({"blocks": 2, "width": 8, "self_attention_blocks": [1], "self_attention_layers": 2,
                             "self_attention_width": 12, "attention_heads": 2, "out_channels": 3})"));
  ASSERT_EQ(model->self_attention->size(), 2u);
  for (const auto& sa : *model->self_attention) torch::nn::init::normal_(sa->as<MassAttention>()->output->weight);
  torch::NoGradGuard no_grad;
  torch::Tensor x = model->input_layer(m.positions);
  for (int b = 0; b < 2; ++b) x = model->blocks[b]->as<PoissonBlock>()->forward(x, m);
  torch::Tensor once = model->self_attention[0]->as<MassAttention>()->forward(x, m.mass);
  const torch::Tensor twice = model->self_attention[1]->as<MassAttention>()->forward(once, m.mass);
  const torch::Tensor out = model->forward({{&m, m.positions, {}}})[0].values;
  EXPECT_LT((out - model->linear_head(twice)).abs().max().item<float>(), 1e-5);
  EXPECT_GT((out - model->linear_head(once)).abs().max().item<float>(), 1e-3);  // the second layer is not skipped
}

TEST(Model, PoseEveryBlockAddsAPoseBiasBeforeEachBlock) {
  // input -> (+ P_0 mlp(pose)) -> block 0 -> (+ P_1 mlp(pose)) -> block 1 -> head, written out by hand.
  torch::manual_seed(6);
  const MeshTensors m = testing::meshTensors(testing::testMeshes()[0].mesh);
  MeshModel model(config(R"({"blocks": 2, "width": 8, "pose_joints": 4, "pose_every_block": true, "token_channels": 16,
                             "out_channels": 3})"));
  EXPECT_TRUE(model->takesPose());
  ASSERT_EQ(model->pose_projections->size(), 2u);
  torch::NoGradGuard no_grad;
  const torch::Tensor pose = torch::randn({12});
  const torch::Tensor code = model->pose_mlp->forward(pose.reshape({1, -1}));
  EXPECT_EQ(code.sizes(), (std::vector<int64_t>{1, 16}));
  torch::Tensor x = model->input_layer(m.positions);
  for (int b = 0; b < 2; ++b) {
    x = x + model->pose_projections[b]->as<torch::nn::Linear>()->forward(code);
    x = model->blocks[b]->as<PoissonBlock>()->forward(x, m);
  }
  const torch::Tensor out = model->forward({{&m, m.positions, pose}})[0].values;
  EXPECT_LT((out - model->linear_head(x)).abs().max().item<float>(), 1e-5);
  // Another pose gives another output; the config round-trips; a missing joint count is refused.
  EXPECT_GT((model->forward({{&m, m.positions, torch::randn({12})}})[0].values - out).abs().max().item<float>(), 1e-4);
  EXPECT_TRUE(parseModelConfig(modelConfigToJson(model->config))->pose_every_block);
  EXPECT_THAT(std::string(parseModelConfig(R"({"pose_every_block": true})").status().message()),
              HasSubstr("pose_every_block needs pose_joints"));
}

TEST(Model, BatchingEqualsOneByOne) {
  torch::manual_seed(1);
  const MeshTensors a = testing::meshTensors(geometry::icosphere(2)),
                    b = testing::meshTensors(testing::testMeshes()[0].mesh);
  for (const std::string json :
       {R"({"blocks": 2, "width": 16, "self_attention_blocks": [0], "out_channels": 5})",
        R"({"backbone": "diffusionnet", "blocks": 2, "width": 16, "self_attention_blocks": [1], "out_channels": 5})",
        R"({"blocks": 2, "width": 16, "cross_attention_blocks": [1], "pose_joints": 4, "head": "njf"})",
        R"({"blocks": 2, "width": 16, "pose_every_block": true, "pose_joints": 4, "head": "njf"})"}) {
    SCOPED_TRACE(json);
    MeshModel model(config(json));
    torch::NoGradGuard no_grad;
    const auto pa = torch::randn({12}), pb = torch::randn({12});
    const auto batch = model->forward({{&a, a.positions, pa}, {&b, b.positions, pb}});
    const auto one_a = model->forward({{&a, a.positions, pa}})[0].values;
    const auto one_b = model->forward({{&b, b.positions, pb}})[0].values;
    EXPECT_LT((batch[0].values - one_a).abs().max().item<float>(), 1e-5);
    EXPECT_LT((batch[1].values - one_b).abs().max().item<float>(), 1e-5);
  }
}

// The fast kernels (oneDNN sgemm, the fused attention, the vectorised complex-MLP and gradient
// passes, the supernodal solve) and the reference path (LibTorch's operators, the reference
// attention kernel, CHOLMOD's solve) give one model the same outputs and gradients to float
// rounding, at 1, 2, 3 and 4 threads.
TEST(Model, EveryKernelPathGivesTheSameOutputsAtOneToFourThreads) {
  const MeshTensors m = testing::meshTensors(geometry::icosphere(3));  // 642 vertices: several attention tiles
  const int saved_threads = omp_get_max_threads();
  for (const std::string json :
       {R"({"blocks": 2, "width": 32, "self_attention_blocks": [0, 1], "attention_heads": 4, "out_channels": 5})",
        R"({"backbone": "diffusionnet", "blocks": 2, "width": 32, "self_attention_blocks": [1], "out_channels": 5})",
        R"({"blocks": 2, "width": 16, "cross_attention_blocks": [1], "pose_joints": 4, "head": "njf"})",
        R"({"blocks": 2, "width": 16, "pose_every_block": true, "pose_joints": 4, "head": "njf"})"}) {
    SCOPED_TRACE(json);
    torch::manual_seed(3);
    MeshModel model(config(json));
    const torch::Tensor pose = torch::randn({12});
    // Outputs under no_grad (the inference kernels) and the parameters' gradients of a loss.
    auto run = [&](geometry::KernelPath path, int threads) {
      const geometry::ScopedKernelPath scoped(path);
      omp_set_num_threads(threads);
      torch::Tensor out;
      {
        torch::NoGradGuard no_grad;
        out = model->forward({{&m, m.positions, pose}})[0].values.clone();
      }
      model->zero_grad();
      (model->forward({{&m, m.positions, pose}})[0].values.square().mean()).backward();
      std::vector<torch::Tensor> grads;
      for (const torch::Tensor& p : model->parameters()) {
        if (p.grad().defined()) grads.push_back(p.grad().clone());
      }
      return std::make_pair(out, grads);
    };
    const auto [reference, reference_grads] = run(geometry::KernelPath::kReference, 1);
    const double scale = reference.abs().max().item<double>();
    double largest = 0.0;
    for (const torch::Tensor& g : reference_grads) largest = std::max(largest, g.abs().max().item<double>());
    ASSERT_GT(scale, 0.0);
    for (const geometry::KernelPath path : {geometry::KernelPath::kFast, geometry::KernelPath::kReference}) {
      for (int threads = 1; threads <= 4; ++threads) {
        SCOPED_TRACE(std::string(geometry::kernelPathName(path)) + ", " + std::to_string(threads) + " threads");
        const auto [out, grads] = run(path, threads);
        EXPECT_LT((out - reference).abs().max().item<double>(), 2e-5 * scale);
        ASSERT_EQ(grads.size(), reference_grads.size());
        // Float rounding of a gradient is amplified by the softmax and by sums whose terms cancel:
        // the reference path at 2 and 4 threads differs from itself at 1 thread by up to 2e-4 of
        // a parameter's largest gradient entry on this mesh (DiffusionNet + SA), so the bound is
        // 1e-3 of it, plus 1e-6 of the model's largest entry for gradients that nearly cancel.
        for (size_t i = 0; i < grads.size(); ++i) {
          const double g = reference_grads[i].abs().max().item<double>();
          EXPECT_LE((grads[i] - reference_grads[i]).abs().max().item<double>(), 1e-3 * g + 1e-6 * largest)
              << "parameter " << i;
        }
      }
    }
  }
  omp_set_num_threads(saved_threads);
}

TEST(Model, SaveAndLoadGiveIdenticalOutputs) {
  torch::manual_seed(2);
  const MeshTensors m = testing::meshTensors(geometry::icosphere(2));
  MeshModel model(config(R"({"blocks": 2, "width": 8, "self_attention_blocks": [1], "out_channels": 3})"));
  const std::string path = "/tmp/meshattn_model_test_" + std::to_string(::getpid()) + ".model";
  ASSERT_TRUE(saveModel(path, model).ok());
  absl::StatusOr<MeshModel> loaded = loadModel(path);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  torch::NoGradGuard no_grad;
  EXPECT_TRUE(torch::equal(model->forward({{&m, m.positions, {}}})[0].values,
                           (*loaded)->forward({{&m, m.positions, {}}})[0].values));
  // A damaged file is refused with a message.
  {
    std::FILE* f = std::fopen(path.c_str(), "r+b");
    std::fseek(f, 15, SEEK_SET);
    const uint32_t bad = 99;
    std::fwrite(&bad, sizeof bad, 1, f);
    std::fclose(f);
  }
  EXPECT_THAT(std::string(loadModel(path).status().message()), HasSubstr("format version 99"));
  std::remove(path.c_str());
  EXPECT_EQ(loadModel("/nonexistent.model").status().code(), absl::StatusCode::kNotFound);
}

std::string readBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

void writeBytes(const std::string& path, const std::string& bytes) {
  std::ofstream(path, std::ios::binary | std::ios::trunc) << bytes;
}

// Version 2 packages carry a checksum: one flipped bit of the weights is DATA_LOSS, not a model
// with a wrong weight. Version 1 packages (no checksum; every package made before it) still load.
TEST(Model, PackagesAreChecksummedAndVersionOneStillLoads) {
  torch::manual_seed(3);
  const MeshTensors m = testing::meshTensors(geometry::icosphere(2));
  MeshModel model(config(R"({"blocks": 1, "width": 8, "out_channels": 3})"));
  const std::string path = "/tmp/meshattn_model_test_v_" + std::to_string(::getpid()) + ".model";
  ASSERT_TRUE(saveModel(path, model).ok());
  const std::string v2 = readBytes(path);
  uint32_t version = 0;
  std::memcpy(&version, v2.data() + 15, sizeof version);
  EXPECT_EQ(version, 2u);

  std::string flipped = v2;
  flipped[v2.size() - 100] ^= 0x10;
  writeBytes(path, flipped);
  absl::StatusOr<MeshModel> damaged = loadModel(path);
  EXPECT_EQ(damaged.status().code(), absl::StatusCode::kDataLoss);
  EXPECT_THAT(std::string(damaged.status().message()), HasSubstr("fails its checksum"));

  std::string v1 = v2.substr(0, v2.size() - 32);  // the same bytes without the digest, as version 1
  const uint32_t one = 1;
  std::memcpy(v1.data() + 15, &one, sizeof one);
  writeBytes(path, v1);
  absl::StatusOr<MeshModel> old = loadModel(path);
  ASSERT_TRUE(old.ok()) << old.status();
  torch::NoGradGuard no_grad;
  EXPECT_TRUE(torch::equal(model->forward({{&m, m.positions, {}}})[0].values,
                           (*old)->forward({{&m, m.positions, {}}})[0].values));
  std::remove(path.c_str());
}

TEST(Model, BadInputsAreRefused) {
  const MeshTensors m = testing::meshTensors(geometry::icosphere(1));
  MeshModel model(config(R"({"blocks": 1, "width": 8, "cross_attention_blocks": [0], "pose_joints": 2})"));
  EXPECT_THROW(model->forward({{&m, m.positions, {}}}), c10::Error);  // no pose
  EXPECT_THROW(model->forward({{&m, torch::zeros({3, 3}), torch::zeros({6})}}), c10::Error);
  EXPECT_THROW(model->forward({}), c10::Error);
}

}  // namespace
}  // namespace meshattn::nn
