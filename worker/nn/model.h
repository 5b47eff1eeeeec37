// Model: a mesh network built from a config (JSON), the inference API, and variable-size batches.
//
//   input -> Linear(in, width) -> [block -> (SA x layers) -> (CA)] x blocks -> head
//
// backbone: PoissonNet or DiffusionNet blocks; after any block, mass-weighted self-attention
// (SA, on that mesh's vertices only) and/or cross-attention (CA) to pose tokens; head: per-vertex
// linear or NJF (vertex positions). A batch concatenates meshes' vertices; per-vertex layers run
// on the concatenation, and everything geometric (gradients, solves, attention) runs per mesh, so
// attention never crosses meshes.
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/container/sequential.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/pimpl.h>
#include <torch/types.h>

#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "worker/geometry/progress.h"
#include "worker/nn/mesh_tensors.h"

namespace meshattn::nn {

enum class Backbone { kPoissonNet, kDiffusionNet };
enum class HeadType { kLinear, kNjf };
enum class InputFeatures { kXyz, kHks, kCustom };

struct ModelConfig {
  Backbone backbone = Backbone::kPoissonNet;
  InputFeatures input = InputFeatures::kXyz;
  int64_t in_channels = 3;  // 3 for xyz, the HKS count for hks
  int64_t width = 128;      // channels of every block
  int64_t blocks = 4;
  std::vector<int64_t> self_attention_blocks;   // 0-based blocks followed by SA
  std::vector<int64_t> cross_attention_blocks;  // 0-based blocks followed by CA
  int64_t self_attention_layers = 1;            // SA layers stacked after each of those blocks
  int64_t self_attention_width = 0;  // channels of SA's queries, keys and values; 0: width (126 in the paper)
  bool self_attention_norm = false;  // SA projects LayerNorm of its input (pre-norm), not the input
  int64_t attention_heads = 1;       // SA and CA; their widths must divide evenly
  bool naive_attention = false;      // SA without the mass (the ablation)
  int64_t pose_joints = 0;           // pose parameters: joints x 3 axis-angle values
  bool concat_pose = false;          // the pose appended to every vertex's input (the baseline to CA)
  // The pose through an MLP (3J -> token_channels -> token_channels, GELU) and, per block, a linear
  // map of its output added to every vertex's input to that block: PoissonNet's own conditioning
  // for reposing, the stronger baseline to CA.
  bool pose_every_block = false;
  int64_t token_channels = 128;
  int64_t cross_attention_width = 128;
  HeadType head = HeadType::kLinear;
  int64_t out_channels = 64;   // linear head only (NJF outputs 3)
  int64_t complex_layers = 2;  // PoissonNet blocks
};

// Parses and checks a config; INVALID_ARGUMENT names the bad field.
absl::StatusOr<ModelConfig> parseModelConfig(const std::string& json);
std::string modelConfigToJson(const ModelConfig& config);

struct ModelInput {
  const MeshTensors* mesh = nullptr;  // not owned
  torch::Tensor features;             // [V, in_channels]
  torch::Tensor pose;                 // [pose_joints * 3] when takesPose()
};

struct ModelOutput {
  torch::Tensor values;                    // [V, out_channels] (linear head) or [V, 3] vertex positions (NJF)
  torch::Tensor jacobian_re, jacobian_im;  // NJF only, [F, 3]
};

class MeshModelImpl : public torch::nn::Module {
 public:
  explicit MeshModelImpl(const ModelConfig& config);
  // One forward pass over several meshes of any sizes; outputs in input order. `progress` is
  // checked after every block (stage "model"): a cancelled caller stops there with
  // GeometryError(kCancelled).
  std::vector<ModelOutput> forward(const std::vector<ModelInput>& batch, const geometry::Progress& progress = {});
  // Whether forward needs ModelInput::pose.
  bool takesPose() const { return configTakesPose(config); }
  static bool configTakesPose(const ModelConfig& c) {
    return !c.cross_attention_blocks.empty() || c.concat_pose || c.pose_every_block;
  }

  ModelConfig config;
  torch::nn::Linear input_layer{nullptr};
  torch::nn::ModuleList blocks{nullptr}, self_attention{nullptr}, cross_attention{nullptr};
  torch::nn::ModuleList pose_tokens{nullptr};
  torch::nn::Sequential pose_mlp{nullptr};          // pose_every_block only
  torch::nn::ModuleList pose_projections{nullptr};  // pose_every_block only: one Linear per block
  torch::nn::Linear linear_head{nullptr};
  torch::nn::ModuleList njf_head{nullptr};
  // Per block: index into self_attention (its first of self_attention_layers) / cross_attention, or -1.
  std::vector<int64_t> sa_index, ca_index;
};
TORCH_MODULE(MeshModel);

}  // namespace meshattn::nn
