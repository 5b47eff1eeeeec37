#include "train/training_example.h"

#include <torch/torch.h>

#include <algorithm>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"
#include "train/deform_dataset.h"
#include "train/gltf_loader.h"
#include "train/hks_dataset.h"
#include "train/iqm_loader.h"
#include "train/retriangulation.h"
#include "train/signals_dataset.h"
#include "worker/geometry/geometry_error.h"
#include "worker/geometry/operator_set.h"
#include "worker/nn/model_package.h"
#include "worker/nn/poisson_block.h"

namespace meshattn::train {
namespace {

namespace fs = std::filesystem;

InstanceSampling samplingOf(const DataConfig& d) {
  InstanceSampling s;
  s.train = d.train;
  s.validation = d.validation;
  s.test = d.test;
  s.seed = d.seed;
  s.pose.max_angle_radians = d.max_angle_degrees * M_PI / 180.0;
  s.pose.min_angle_radians = d.min_angle_degrees * M_PI / 180.0;
  s.vary_shape = d.vary_shape;
  return s;
}

std::vector<TrainingExample>& splitOf(TrainingSets& sets, Split s) {
  return s == Split::kTrain ? sets.train : s == Split::kValidation ? sets.validation : sets.test;
}

torch::Tensor poseTensor(const Pose& pose) { return nn::toTensor(Eigen::MatrixXd(pose)).reshape({-1}); }

// Signals: the dataset's own instances, plus partial copies of a share of the training ones.
absl::Status addSignals(const TrainingConfig& c, const SkinnedCharacter& character, const std::string& data_folder,
                        const std::string& cache, const geometry::Progress& progress, TrainingSets* sets) {
  SignalsDatasetOptions o;
  if (!c.data.targets.empty()) o.targets_folder = (fs::path(data_folder) / c.data.targets).string();
  o.signals = int(c.model.out_channels);
  o.sampling = samplingOf(c.data);
  o.train_remeshing = c.data.train_remeshing;
  o.validation_remeshing = c.data.validation_remeshing;
  o.test_remeshing = c.data.test_remeshing;
  o.test_every_remeshing = c.data.test_every_remeshing;
  absl::StatusOr<SignalsDataset> d = buildSignalsDataset(character, o, cache, progress);
  if (!d.ok()) return d.status();
  sets->signal_targets_sha256 = d->targets_sha256;
  // Targets in the unit-area convention of the inputs: M-orthonormal on the rest mesh scaled to unit area.
  geometry::OperatorOptions mass_only;
  mass_only.vertex_operators = false;
  mass_only.eigen.k = 0;
  const float unit = float(std::sqrt(geometry::computeOperators(character.rest, mass_only).M.sum()));
  const int every = c.data.partial_fraction > 0 ? std::max(1, int(std::lround(1.0 / c.data.partial_fraction))) : 0;
  for (size_t i = 0; i < d->samples.size(); ++i) {
    const SignalSample& s = d->samples[i];
    progress.check("examples", double(i) / double(d->samples.size()));
    if (sets->test_only && s.split != Split::kTest) continue;
    geometry::SurfaceMesh mesh = s.mesh;
    Eigen::MatrixXf signals = s.signals * unit;
    std::string variant = toString(s.remeshing);
    if (s.split == Split::kTrain && every > 0 && s.index % every == 0) {
      // Partiality augmentation: random patches removed; the kept vertices keep their signals.
      std::mt19937_64 rng(c.data.seed * 0x9E3779B97F4A7C15ull + uint64_t(s.index));
      const double fraction = std::uniform_real_distribution<double>(0.05, std::max(0.05, c.data.max_removed))(rng);
      const Retriangulation cut = removePatches(mesh, fraction, rng());
      Eigen::MatrixXf kept(cut.mesh.numVertices(), signals.cols());
      for (int64_t v = 0; v < cut.mesh.numVertices(); ++v) {
        kept.row(v) = signals.row(nearestSourceVertex(mesh, cut.source[size_t(v)]));
      }
      mesh = cut.mesh;
      signals = kept;
      variant += "+partial";
    }
    TrainingExample e;
    e.label = absl::StrCat(toString(s.split), " ", s.index, " ", variant);
    e.split = s.split;
    e.variant = variant;
    e.instance = s.index;
    e.input = prepareMesh(mesh, c.model, c.training.operator_eigenpairs);
    e.target = nn::toTensor(signals.cast<double>());
    splitOf(*sets, s.split).push_back(std::move(e));
  }
  return absl::OkStatus();
}

absl::Status addDeform(const TrainingConfig& c, const SkinnedCharacter& character, const std::string& cache,
                       const geometry::Progress& progress, TrainingSets* sets) {
  absl::StatusOr<nn::MeshModel> encoder = loadSignalsEncoder(c);
  if (!encoder.ok()) return encoder.status();
  DeformDatasetOptions o;
  o.sampling = samplingOf(c.data);
  o.arbitrary_source = c.data.arbitrary_source;
  absl::StatusOr<DeformDataset> d = buildDeformDataset(character, o, cache, progress);
  if (!d.ok()) return d.status();
  for (size_t i = 0; i < d->samples.size(); ++i) {
    const DeformSample& s = d->samples[i];
    progress.check("examples", double(i) / double(d->samples.size()));
    if (sets->test_only && s.split != Split::kTest) continue;
    TrainingExample e = deformExample(c, s.source, s.target_pose, s.target, d->finger_vertices, &*encoder);
    e.label = absl::StrCat(toString(s.split), " ", s.index);
    e.split = s.split;
    splitOf(*sets, s.split).push_back(std::move(e));
  }
  return absl::OkStatus();
}

absl::Status addHks(const TrainingConfig& c, const std::string& folder, const std::string& cache,
                    const geometry::Progress& progress, TrainingSets* sets) {
  std::vector<std::string> paths;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(folder, ec)) {
    const std::string ext = absl::AsciiStrToLower(entry.path().extension().string());
    if (ext == ".off" || ext == ".obj" || ext == ".ply" || ext == ".stl") paths.push_back(entry.path().string());
  }
  if (ec) return absl::NotFoundError(absl::StrCat("data.meshes: cannot list ", folder, ": ", ec.message()));
  std::sort(paths.begin(), paths.end());
  HksDatasetOptions o;
  o.folds = c.data.hks_folds;
  o.fold = c.data.hks_fold;
  if (sets->test_only && o.folds == 0) {  // the folds are dealt over the usable meshes: all are read
    std::vector<std::string> test;
    for (const std::string& p : paths)
      if (hksSplitOf(fs::path(p).stem().string(), o) == Split::kTest) test.push_back(p);
    paths = test;
  }
  o.eigenpairs = c.data.hks_eigenpairs;
  o.times = int(c.model.out_channels);
  o.min_vertices = c.data.hks_min_vertices;
  o.max_vertices = c.data.hks_max_vertices;
  absl::StatusOr<HksDataset> d = buildHksDataset(paths, o, cache, progress);
  if (!d.ok()) return d.status();
  sets->skipped = d->skipped;
  for (size_t i = 0; i < d->samples.size(); ++i) {
    const HksSample& s = d->samples[i];
    progress.check("examples", double(i) / double(d->samples.size()));
    TrainingExample e;
    e.label = absl::StrCat(toString(s.split), " ", s.name);
    e.split = s.split;
    e.variant = s.name;
    e.input = prepareMesh(s.mesh, c.model, c.training.operator_eigenpairs);
    e.target = nn::toTensor(s.hks.cast<double>());
    splitOf(*sets, s.split).push_back(std::move(e));
  }
  return absl::OkStatus();
}

}  // namespace

nn::ModelInput modelInput(const TrainingExample& e) {
  nn::ModelInput in;
  in.mesh = e.input.tensors.get();
  in.features = e.input.features;
  in.pose = e.pose;
  return in;
}

TrainingExample deformExample(const TrainingConfig& c, const geometry::SurfaceMesh& source, const Pose& target_pose,
                              const geometry::Vertices& target_positions, const std::vector<char>& finger_vertices,
                              nn::MeshModel* encoder) {
  TrainingExample e;
  if (encoder != nullptr && !encoder->is_empty()) {
    nn::ModelConfig xyz = c.model;
    xyz.input = nn::InputFeatures::kXyz;
    xyz.in_channels = 3;
    e.input = prepareMesh(source, xyz, c.training.operator_eigenpairs);
    torch::NoGradGuard no_grad;
    (*encoder)->eval();
    const torch::Tensor signals = (*encoder)->forward({{e.input.tensors.get(), e.input.features, {}}})[0].values;
    e.input.features = torch::cat({e.input.features, signals}, 1);
  } else {
    e.input = prepareMesh(source, c.model, c.training.operator_eigenpairs);
  }
  e.pose = poseTensor(target_pose);
  // The target in the source's normalisation, centred like the NJF output.
  torch::Tensor target = tasks::normalizedPositions({target_positions, source.F}, e.input.normalization);
  const torch::Tensor mass = e.input.tensors->mass.reshape({-1, 1});
  e.target = target - (mass * target).sum(0, true) / mass.sum();
  {
    torch::NoGradGuard no_grad;
    std::tie(e.jacobian_re, e.jacobian_im) = nn::faceGradients(*e.input.tensors, e.target);
  }
  Eigen::VectorXd finger(Eigen::Index(finger_vertices.size()));
  for (size_t v = 0; v < finger_vertices.size(); ++v) finger(Eigen::Index(v)) = finger_vertices[v] ? 1.0 : 0.0;
  e.finger = nn::toTensor(finger).reshape({-1});
  return e;
}

PreparedMesh prepareMesh(const geometry::SurfaceMesh& mesh, const nn::ModelConfig& config, int eigenpairs) {
  const bool diffusion = config.backbone == nn::Backbone::kDiffusionNet;
  geometry::OperatorOptions o;
  o.vertex_operators = diffusion;
  o.eigen.k = diffusion || config.input == nn::InputFeatures::kHks
                  ? int(std::min<int64_t>(eigenpairs, std::max<int64_t>(2, mesh.numVertices() - 2)))
                  : 0;
  const geometry::OperatorSet ops = geometry::computeOperators(mesh, o);
  PreparedMesh p;
  p.mesh = mesh;
  p.normalization = tasks::unitAreaNormalization(mesh, ops.M);
  p.tensors = std::make_shared<const nn::MeshTensors>(
      nn::makeMeshTensors(mesh, ops, p.normalization.scale, p.normalization.centre));
  p.features = tasks::modelFeatures(config, mesh, ops);
  return p;
}

std::string testSetsKey(const TrainingConfig& c) {
  const DataConfig& d = c.data;
  const auto names = [](const std::vector<Remeshing>& kinds) {
    std::vector<std::string> out;
    for (Remeshing r : kinds) out.push_back(toString(r));
    return out;
  };
  const nlohmann::json key = {{"task", int(c.task)},
                              {"character", d.character},
                              {"meshes", d.meshes},
                              {"train", d.train},
                              {"validation", d.validation},
                              {"test", d.test},
                              {"seed", d.seed},
                              {"max_angle_degrees", d.max_angle_degrees},
                              {"min_angle_degrees", d.min_angle_degrees},
                              {"vary_shape", d.vary_shape},
                              {"arbitrary_source", d.arbitrary_source},
                              {"train_remeshing", names(d.train_remeshing)},
                              {"validation_remeshing", names(d.validation_remeshing)},
                              {"test_remeshing", names(d.test_remeshing)},
                              {"test_every_remeshing", d.test_every_remeshing},
                              {"hks_eigenpairs", d.hks_eigenpairs},
                              {"hks_min_vertices", d.hks_min_vertices},
                              {"hks_max_vertices", d.hks_max_vertices},
                              {"hks_folds", d.hks_folds},
                              {"hks_fold", d.hks_fold},
                              {"targets", d.targets},
                              {"signals_encoder", d.signals_encoder},
                              {"backbone", int(c.model.backbone)},
                              {"input", int(c.model.input)},
                              {"in_channels", c.model.in_channels},
                              {"out_channels", c.model.out_channels},
                              {"operator_eigenpairs", c.training.operator_eigenpairs}};
  return key.dump();
}

absl::StatusOr<nn::MeshModel> loadSignalsEncoder(const TrainingConfig& c) {
  if (c.data.signals_encoder.empty()) return nn::MeshModel(nullptr);
  absl::StatusOr<nn::MeshModel> m = nn::loadModel(c.data.signals_encoder);
  if (!m.ok()) return m.status();
  const nn::ModelConfig& e = (*m)->config;
  if (e.backbone != nn::Backbone::kPoissonNet || e.input != nn::InputFeatures::kXyz ||
      e.head != nn::HeadType::kLinear || (*m)->takesPose()) {
    return absl::InvalidArgumentError(
        absl::StrCat("data.signals_encoder: ", c.data.signals_encoder, " is not a PoissonNet signals model on xyz"));
  }
  if (c.model.in_channels != 3 + e.out_channels) {
    return absl::InvalidArgumentError(absl::StrCat("model.in_channels: ", c.model.in_channels,
                                                   " but the encoder gives 3 + ", e.out_channels, " input channels"));
  }
  return m;
}

absl::StatusOr<SkinnedCharacter> loadCharacter(const std::string& path) {
  const std::string ext = absl::AsciiStrToLower(fs::path(path).extension().string());
  if (ext == ".glb") {
    absl::StatusOr<SkinnedCharacter> c = loadGlbCharacter(path);
    if (!c.ok()) return c.status();
    return largestPiece(*c);
  }
  if (ext == ".iqm") {
    absl::StatusOr<IqmCharacter> c = loadIqmCharacter(path);
    if (!c.ok()) return c.status();
    return largestPiece(c->character);
  }
  return absl::InvalidArgumentError(absl::StrCat("data.character: ", path, " is neither .glb nor .iqm"));
}

absl::StatusOr<TrainingSets> buildTrainingSets(const TrainingConfig& c, const std::string& data_folder,
                                               const std::string& cache_folder, const geometry::Progress& progress,
                                               bool test_only) {
  TrainingSets sets;
  sets.test_only = test_only;
  try {
    if (c.task == tasks::ModelTask::kHks) {
      if (absl::Status s = addHks(c, (fs::path(data_folder) / c.data.meshes).string(), cache_folder, progress, &sets);
          !s.ok())
        return s;
    } else {
      absl::StatusOr<SkinnedCharacter> character = loadCharacter((fs::path(data_folder) / c.data.character).string());
      if (!character.ok()) return character.status();
      sets.pose_joints = character->numJoints();
      if (c.model.pose_joints != 0 && c.model.pose_joints != sets.pose_joints) {
        return absl::InvalidArgumentError(absl::StrCat("model.pose_joints: ", c.model.pose_joints, " but ",
                                                       c.data.character, " has ", sets.pose_joints, " joints"));
      }
      absl::Status s = c.task == tasks::ModelTask::kSignals
                           ? addSignals(c, *character, data_folder, cache_folder, progress, &sets)
                           : addDeform(c, *character, cache_folder, progress, &sets);
      if (!s.ok()) return s;
    }
  } catch (const geometry::GeometryError& e) {
    return geometry::toStatus(e);
  }
  if (test_only && !sets.test.empty()) return sets;
  if (sets.train.empty() || sets.validation.empty() || sets.test.empty()) {
    return absl::InvalidArgumentError(absl::StrCat("the dataset has ", sets.train.size(), " training, ",
                                                   sets.validation.size(), " validation and ", sets.test.size(),
                                                   " test examples; each split needs at least one"));
  }
  return sets;
}

}  // namespace meshattn::train
