// TrainingExample: one mesh of a dataset made ready for a network: its operators as tensors, the
// input features, the conditioning pose and the targets, in the model_inputs.h conventions.
//
// buildTrainingSets turns a TrainingConfig's dataset (signals, deform or hks) into examples of the
// three splits; prepareMesh does the mesh half for any mesh (evaluation, correspondence pairs).
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "train/instance_sampling.h"
#include "train/training_config.h"
#include "worker/geometry/progress.h"
#include "worker/nn/mesh_tensors.h"
#include "worker/tasks/model_inputs.h"

namespace meshattn::train {

struct PreparedMesh {
  geometry::SurfaceMesh mesh;                      // V: #V x 3, F: #F x 3
  std::shared_ptr<const nn::MeshTensors> tensors;  // at unit area (normalised positions and metric)
  torch::Tensor features;                          // [V, in_channels] float32
  tasks::Normalization normalization;              // of the positions (xyz input, NJF output)
};

// Operators for `config` (vertex operators and `eigenpairs` eigenpairs for DiffusionNet, eigenpairs
// for hks input), tensors and features. Throws GeometryError for a mesh the operators refuse.
PreparedMesh prepareMesh(const geometry::SurfaceMesh& mesh, const nn::ModelConfig& config, int eigenpairs);

struct TrainingExample {
  std::string label;  // "test 61 coarsened", "test bunny"
  Split split = Split::kTrain;
  std::string variant;  // the re-triangulation kind (signals), "" otherwise
  int instance = -1;    // signals: the dataset instance; its re-triangulations share it
  PreparedMesh input;
  torch::Tensor pose;         // [3 J] float32 (deform)
  torch::Tensor target;       // [V, C]: signals or HKS; deform: normalised target positions [V, 3]
  torch::Tensor jacobian_re;  // deform: the target's face gradients [F, 3] each
  torch::Tensor jacobian_im;
  torch::Tensor finger;  // deform: [V] float32, 1 on finger vertices
};

// The network input of an example (mesh tensors, features, pose), without augmentation.
nn::ModelInput modelInput(const TrainingExample& example);

// A deformation example: `source` posed to `target_positions` (V: #V x 3) by `target_pose`;
// `finger_vertices` (#V, 0/1) marks the vertices the loss weights extra. With `encoder` (the
// config's data.signals_encoder, loadSignalsEncoder), the input features are the normalised
// positions followed by the encoder's predictions on the source, [V, 3 + C].
TrainingExample deformExample(const TrainingConfig& config, const geometry::SurfaceMesh& source,
                              const Pose& target_pose, const geometry::Vertices& target_positions,
                              const std::vector<char>& finger_vertices, nn::MeshModel* encoder = nullptr);

// The signals model a config's data.signals_encoder names, or an empty model (nullptr inside)
// without one. INVALID_ARGUMENT unless it is a PoissonNet model on xyz with a linear head whose
// outputs plus 3 make the config's in_channels; the loader's error for a missing or damaged file.
absl::StatusOr<nn::MeshModel> loadSignalsEncoder(const TrainingConfig& config);

struct TrainingSets {
  std::vector<TrainingExample> train, validation, test;
  int64_t pose_joints = 0;            // the character's joints (deform)
  std::vector<std::string> skipped;   // hks: meshes left out, with the reason
  bool test_only = false;             // only `test` was prepared
  std::string signal_targets_sha256;  // signals: the SHA-256 of the targets file (signal_targets.h)
};

// Builds the dataset the config names (cached under `cache_folder` when not empty), then the
// examples. Deform targets are normalised with the source's normalisation and centred like the
// NJF output (zero mass-weighted mean). INVALID_ARGUMENT when the model does not fit the data
// (out_channels against the signal or HKS count, pose_joints against the character).
// `test_only`: only the test examples are prepared (and, for hks, only test meshes are read).
absl::StatusOr<TrainingSets> buildTrainingSets(const TrainingConfig& config, const std::string& data_folder,
                                               const std::string& cache_folder, const geometry::Progress& progress = {},
                                               bool test_only = false);

// What buildTrainingSets(config, ..., test_only = true) depends on, as a string: two configs with
// the same key build the same test examples (the task, every data field but the training-only
// partial_fraction and max_removed, and what prepareMesh reads: backbone, input, in_channels,
// out_channels, operator_eigenpairs). For sharing test sets between models of one data.
std::string testSetsKey(const TrainingConfig& config);

// The character a config names: GLB or IQM by extension, reduced to its largest piece
// (largestPiece: one-piece characters are unchanged).
absl::StatusOr<SkinnedCharacter> loadCharacter(const std::string& path);

}  // namespace meshattn::train
