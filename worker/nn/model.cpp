#include "worker/nn/model.h"

#include <torch/torch.h>

#include <algorithm>
#include <nlohmann/json.hpp>
#include <type_traits>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "worker/nn/cross_attention.h"
#include "worker/nn/diffusion_block.h"
#include "worker/nn/gemm.h"
#include "worker/nn/mass_attention.h"
#include "worker/nn/njf_head.h"
#include "worker/nn/poisson_block.h"

namespace meshattn::nn {
namespace {

using nlohmann::json;

// The JSON names of the enums' values.
template <typename E>
using EnumNames = std::vector<std::pair<E, const char*>>;
const EnumNames<Backbone>& names(Backbone) {
  static const EnumNames<Backbone> n = {{Backbone::kPoissonNet, "poissonnet"},
                                        {Backbone::kDiffusionNet, "diffusionnet"}};
  return n;
}
const EnumNames<InputFeatures>& names(InputFeatures) {
  static const EnumNames<InputFeatures> n = {
      {InputFeatures::kXyz, "xyz"}, {InputFeatures::kHks, "hks"}, {InputFeatures::kCustom, "custom"}};
  return n;
}
const EnumNames<HeadType>& names(HeadType) {
  static const EnumNames<HeadType> n = {{HeadType::kLinear, "linear"}, {HeadType::kNjf, "njf"}};
  return n;
}

// Every field of ModelConfig with its JSON name, declared once: parsing, writing and the
// unknown-field check all walk this list.
template <typename Config, typename Visit>
void visitFields(Config& c, Visit&& visit) {
  visit("backbone", c.backbone);
  visit("input", c.input);
  visit("in_channels", c.in_channels);
  visit("width", c.width);
  visit("blocks", c.blocks);
  visit("self_attention_blocks", c.self_attention_blocks);
  visit("cross_attention_blocks", c.cross_attention_blocks);
  visit("self_attention_layers", c.self_attention_layers);
  visit("self_attention_width", c.self_attention_width);
  visit("self_attention_norm", c.self_attention_norm);
  visit("attention_heads", c.attention_heads);
  visit("naive_attention", c.naive_attention);
  visit("pose_joints", c.pose_joints);
  visit("concat_pose", c.concat_pose);
  visit("pose_every_block", c.pose_every_block);
  visit("token_channels", c.token_channels);
  visit("cross_attention_width", c.cross_attention_width);
  visit("head", c.head);
  visit("out_channels", c.out_channels);
  visit("complex_layers", c.complex_layers);
}

template <typename T>
absl::Status readField(const json& j, const char* name, T* out) {
  if (!j.contains(name)) return absl::OkStatus();
  if constexpr (std::is_enum_v<T>) {
    std::string value;
    if (absl::Status s = readField(j, name, &value); !s.ok()) return s;
    std::string choices;
    for (const auto& [e, text] : names(T{})) {
      if (value == text) {
        *out = e;
        return absl::OkStatus();
      }
      choices += choices.empty() ? text : absl::StrCat(", ", text);
    }
    return absl::InvalidArgumentError(absl::StrCat("model config: ", name, " '", value, "' is not one of ", choices));
  } else {
    try {
      *out = j.at(name).get<T>();
    } catch (const json::exception& e) {
      return absl::InvalidArgumentError(absl::StrCat("model config field '", name, "': ", e.what()));
    }
    return absl::OkStatus();
  }
}

template <typename T>
json fieldJson(const T& value) {
  if constexpr (std::is_enum_v<T>) {
    for (const auto& [e, text] : names(T{})) {
      if (e == value) return text;
    }
    return nullptr;
  } else {
    return value;
  }
}

// The checks of a config whose fields all parsed.
absl::Status checkModelConfig(const ModelConfig& c) {
  if (c.in_channels < 1) return absl::InvalidArgumentError("model config: in_channels must be at least 1");
  if (c.input == InputFeatures::kXyz && c.in_channels != 3)
    return absl::InvalidArgumentError("model config: xyz input has 3 channels");
  if (c.width < 1) return absl::InvalidArgumentError("model config: width must be at least 1");
  if (c.blocks < 1) return absl::InvalidArgumentError("model config: blocks must be at least 1");
  if (c.self_attention_layers < 1) {
    return absl::InvalidArgumentError("model config: self_attention_layers must be at least 1");
  }
  if (c.self_attention_width < 0) {
    return absl::InvalidArgumentError("model config: self_attention_width must be positive (or 0 for the width)");
  }
  if (c.attention_heads < 1) return absl::InvalidArgumentError("model config: attention_heads must be at least 1");
  // The heads split SA's width (always checked, as the width was before SA had its own) and CA's
  // when the model has CA.
  auto split = [&](const std::string& name, int64_t value) {
    return value % c.attention_heads == 0
               ? absl::OkStatus()
               : absl::InvalidArgumentError(absl::StrCat("model config: ", name, " ", value, " does not split into ",
                                                         c.attention_heads, " attention heads"));
  };
  if (absl::Status s =
          c.self_attention_width > 0 ? split("self_attention_width", c.self_attention_width) : split("width", c.width);
      !s.ok()) {
    return s;
  }
  if (absl::Status s = split("cross_attention_width", c.cross_attention_width);
      !s.ok() && !c.cross_attention_blocks.empty()) {
    return s;
  }
  for (const auto* list : {&c.self_attention_blocks, &c.cross_attention_blocks}) {
    for (int64_t b : *list) {
      if (b < 0 || b >= c.blocks) {
        return absl::InvalidArgumentError(
            absl::StrCat("model config: attention after block ", b, " but the model has ", c.blocks, " blocks"));
      }
    }
  }
  if (!c.cross_attention_blocks.empty() && c.pose_joints < 1) {
    return absl::InvalidArgumentError("model config: cross-attention needs pose_joints >= 1");
  }
  if (c.concat_pose && c.pose_joints < 1)
    return absl::InvalidArgumentError("model config: concat_pose needs pose_joints >= 1");
  if (c.pose_every_block && c.pose_joints < 1)
    return absl::InvalidArgumentError("model config: pose_every_block needs pose_joints >= 1");
  if (c.head == HeadType::kLinear && c.out_channels < 1)
    return absl::InvalidArgumentError("model config: out_channels must be at least 1");
  if (c.complex_layers < 1) return absl::InvalidArgumentError("model config: complex_layers must be at least 1");
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<ModelConfig> parseModelConfig(const std::string& text) {
  json j;
  try {
    j = json::parse(text);
  } catch (const json::exception& e) {
    return absl::InvalidArgumentError(absl::StrCat("model config is not valid JSON: ", e.what()));
  }
  if (!j.is_object()) return absl::InvalidArgumentError("model config must be a JSON object");
  ModelConfig c;
  std::vector<std::string> known;
  visitFields(c, [&](const char* name, auto&) { known.push_back(name); });
  for (const auto& [key, value] : j.items()) {
    if (std::find(known.begin(), known.end(), key) == known.end()) {
      return absl::InvalidArgumentError(absl::StrCat("model config has an unknown field '", key, "'"));
    }
  }
  absl::Status status;
  visitFields(c, [&](const char* name, auto& field) {
    if (status.ok()) status = readField(j, name, &field);
  });
  if (!status.ok()) return status;
  if (absl::Status s = checkModelConfig(c); !s.ok()) return s;
  return c;
}

std::string modelConfigToJson(const ModelConfig& c) {
  json j;
  visitFields(c, [&](const char* name, const auto& field) { j[name] = fieldJson(field); });
  return j.dump();
}

MeshModelImpl::MeshModelImpl(const ModelConfig& config_) : config(config_) {
  const int64_t w = config.width;
  const int64_t pose_inputs = config.concat_pose ? 3 * config.pose_joints : 0;
  input_layer = register_module("input", torch::nn::Linear(config.in_channels + pose_inputs, w));
  blocks = register_module("blocks", torch::nn::ModuleList());
  self_attention = register_module("self_attention", torch::nn::ModuleList());
  cross_attention = register_module("cross_attention", torch::nn::ModuleList());
  pose_tokens = register_module("pose_tokens", torch::nn::ModuleList());
  for (int64_t b = 0; b < config.blocks; ++b) {
    if (config.backbone == Backbone::kPoissonNet) {
      blocks->push_back(PoissonBlock(PoissonBlockOptions(w).complex_layers(config.complex_layers)));
    } else {
      blocks->push_back(DiffusionBlock(DiffusionBlockOptions(w)));
    }
    const bool sa = std::count(config.self_attention_blocks.begin(), config.self_attention_blocks.end(), b) > 0;
    const bool ca = std::count(config.cross_attention_blocks.begin(), config.cross_attention_blocks.end(), b) > 0;
    sa_index.push_back(sa ? static_cast<int64_t>(self_attention->size()) : -1);
    ca_index.push_back(ca ? static_cast<int64_t>(cross_attention->size()) : -1);
    for (int64_t l = 0; sa && l < config.self_attention_layers; ++l)
      self_attention->push_back(MassAttention(MassAttentionOptions(w)
                                                  .width(config.self_attention_width)
                                                  .heads(config.attention_heads)
                                                  .naive(config.naive_attention)
                                                  .normalize(config.self_attention_norm)));
    if (ca) {
      cross_attention->push_back(CrossAttention(CrossAttentionOptions(w, config.token_channels)
                                                    .width(config.cross_attention_width)
                                                    .heads(config.attention_heads)));
    }
  }
  if (!config.cross_attention_blocks.empty()) {
    pose_tokens->push_back(PoseTokens(PoseTokensOptions(config.pose_joints, config.token_channels)));
  }
  if (config.pose_every_block) {
    pose_mlp = register_module(
        "pose_mlp",
        torch::nn::Sequential(torch::nn::Linear(3 * config.pose_joints, config.token_channels), torch::nn::GELU(),
                              torch::nn::Linear(config.token_channels, config.token_channels)));
    pose_projections = register_module("pose_projections", torch::nn::ModuleList());
    for (int64_t b = 0; b < config.blocks; ++b)
      pose_projections->push_back(torch::nn::Linear(config.token_channels, w));
  }
  if (config.head == HeadType::kLinear) {
    linear_head = register_module("linear_head", torch::nn::Linear(w, config.out_channels));
  } else {
    njf_head = register_module("njf_head", torch::nn::ModuleList(NjfHead(w)));
  }
}

std::vector<ModelOutput> MeshModelImpl::forward(const std::vector<ModelInput>& batch,
                                                const geometry::Progress& progress) {
  TORCH_CHECK(!batch.empty(), "MeshModel: empty batch");
  std::vector<int64_t> sizes;
  std::vector<torch::Tensor> features;
  std::vector<torch::Tensor> tokens(batch.size()), pose_codes(batch.size());
  for (size_t i = 0; i < batch.size(); ++i) {
    const ModelInput& in = batch[i];
    TORCH_CHECK(in.mesh != nullptr, "MeshModel: batch item ", i, " has no mesh");
    TORCH_CHECK(in.features.dim() == 2 && in.features.size(0) == in.mesh->num_vertices &&
                    in.features.size(1) == config.in_channels,
                "MeshModel: batch item ", i, " features must be [", in.mesh->num_vertices, ", ", config.in_channels,
                "], got ", in.features.sizes());
    if (takesPose()) {
      TORCH_CHECK(in.pose.defined() && in.pose.numel() == config.pose_joints * 3, "MeshModel: batch item ", i,
                  " needs a pose of ", config.pose_joints * 3, " values");
    }
    if (!config.cross_attention_blocks.empty()) {
      tokens[i] = pose_tokens[0]->as<PoseTokens>()->forward(in.pose.to(torch::kFloat32));
    }
    if (config.pose_every_block) pose_codes[i] = pose_mlp->forward(in.pose.to(torch::kFloat32).reshape({1, -1}));
    sizes.push_back(in.mesh->num_vertices);
    torch::Tensor f = in.features.to(torch::kFloat32);
    if (config.concat_pose) {
      f = torch::cat({f, in.pose.to(torch::kFloat32).reshape({1, -1}).expand({f.size(0), -1})}, 1);
    }
    features.push_back(f);
  }
  // Per-vertex layers on the concatenation; per-mesh operators on the pieces.
  // DiffusionNet's first block takes the input layer in (it folds the layer into its own linear maps).
  const bool fold_input = config.backbone == Backbone::kDiffusionNet && config.blocks > 0;
  const torch::Tensor input = torch::cat(features, 0);
  torch::Tensor x = fold_input ? input : linear(input_layer, input);
  auto per_mesh = [&](const torch::Tensor& all, const std::function<torch::Tensor(const torch::Tensor&, size_t)>& fn) {
    if (sizes.size() == 1) return fn(all, 0);  // no split and copy for a single mesh
    std::vector<torch::Tensor> pieces = all.split_with_sizes(sizes, 0);
    for (size_t i = 0; i < pieces.size(); ++i) pieces[i] = fn(pieces[i], i);
    return torch::cat(pieces, 0);
  };
  progress.check("model", 0.0);
  for (int64_t b = 0; b < config.blocks; ++b) {
    x = per_mesh(x, [&](const torch::Tensor& x_in, size_t i) -> torch::Tensor {
      // [V, w] + [1, w]: the block's pose bias on every vertex.
      const torch::Tensor xi =
          config.pose_every_block ? x_in + pose_projections[b]->as<torch::nn::Linear>()->forward(pose_codes[i]) : x_in;
      torch::Tensor y =
          config.backbone == Backbone::kPoissonNet ? blocks[b]->as<PoissonBlock>()->forward(xi, *batch[i].mesh)
          : (b == 0 && fold_input) ? blocks[b]->as<DiffusionBlock>()->forward(xi, input_layer, *batch[i].mesh)
                                   : blocks[b]->as<DiffusionBlock>()->forward(xi, *batch[i].mesh);
      for (int64_t l = 0; sa_index[b] >= 0 && l < config.self_attention_layers; ++l) {
        y = self_attention[sa_index[b] + l]->as<MassAttention>()->forward(y, batch[i].mesh->mass);
      }
      if (ca_index[b] >= 0) y = cross_attention[ca_index[b]]->as<CrossAttention>()->forward(y, tokens[i]);
      return y;
    });
    progress.check("model", double(b + 1) / double(config.blocks + 1));
  }
  std::vector<ModelOutput> outputs(batch.size());
  if (config.head == HeadType::kLinear) {
    const std::vector<torch::Tensor> pieces = linear(linear_head, x).split_with_sizes(sizes, 0);
    for (size_t i = 0; i < pieces.size(); ++i) outputs[i].values = pieces[i];
  } else {
    const std::vector<torch::Tensor> pieces = x.split_with_sizes(sizes, 0);
    for (size_t i = 0; i < pieces.size(); ++i) {
      NjfOutput o = njf_head[0]->as<NjfHead>()->forward(pieces[i], *batch[i].mesh);
      outputs[i] = {o.vertices, o.jacobian_re, o.jacobian_im};
    }
  }
  return outputs;
}

}  // namespace meshattn::nn
