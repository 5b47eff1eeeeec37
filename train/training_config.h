// TrainingConfig: everything one `meshattn-train` run depends on, parsed once from its JSON file.
//
//   { "task": "signals" | "deform" | "hks",
//     "name": "hand-signals", "description": "...", "version": "1", "default": true,
//     "model": { ...a model config (model.h)... } or "model": "models/configs/X.json",
//     "data": { ...DataConfig fields... },
//     "training": { ...TrainingOptions fields... } }
//
// Unknown fields are errors (a typo must not silently fall back to a default). Paths in "data"
// are relative to the data folder (`--data`, default data/); a "model" path is relative to the
// config file's folder.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "train/signals_dataset.h"
#include "worker/nn/model.h"
#include "worker/tasks/model_registry.h"

namespace meshattn::train {

enum class LearningRateSchedule { kConstant, kCosine, kStep };
// How signals and HKS losses average over vertices: each vertex alike, or by its lumped mass (an
// integral over the surface, which does not favour the densely meshed parts of a mesh).
enum class LossWeighting { kVertex, kArea };

// A field that changes the test examples must also be listed in testSetsKey (training_example.h).
struct DataConfig {
  std::string character;                      // signals, deform: a .glb or .iqm skinned character
  std::string meshes;                         // hks: a folder of meshes (OBJ, PLY, OFF, STL)
  int train = 48, validation = 8, test = 16;  // instances per split (signals, deform)
  uint64_t seed = 1;                          // the dataset's seed (independent of the training seed)
  double max_angle_degrees = 30;              // per-joint pose range
  double min_angle_degrees = 0;               // ... from this angle (an unseen band when above 0)
  bool vary_shape = true;
  bool arbitrary_source = false;  // deform: sources are random poses, not the rest pose
  // signals: the re-triangulation kinds of each split (signals_dataset.h); validation empty: the
  // test kinds; with test_every_remeshing every test instance is scored in every test kind.
  std::vector<Remeshing> train_remeshing = {Remeshing::kOriginal, Remeshing::kRandomRemesh};
  std::vector<Remeshing> validation_remeshing = {};
  std::vector<Remeshing> test_remeshing = {Remeshing::kOriginal, Remeshing::kCoarsened, Remeshing::kSubdivided,
                                           Remeshing::kVariableDensity};
  bool test_every_remeshing = false;
  double partial_fraction = 0;  // signals: share of training instances with random patches removed
  double max_removed = 0.3;     // ... removing up to this share of the faces
  int hks_eigenpairs = 128;     // hks targets
  int hks_min_vertices = 1000, hks_max_vertices = 5000;
  int hks_folds = 0, hks_fold = 0;  // hks: k-fold cross-validation (hks_dataset.h); 0: the hash split
  // signals: the folder of the template's targets (signal_targets.h), relative to the data folder;
  // "" computes them each time and stores nothing (the tests' tiny models).
  std::string targets = "targets";
  // deform: a signals model package (relative to the working directory, the repository root) whose
  // predicted canonical signals on the source follow the normalised positions as input features
  // (the positional-encoding ablation); the model's input is then "custom" with 3 + its outputs.
  std::string signals_encoder;
};

struct TrainingOptions {
  int steps = 1000;
  int batch_meshes = 4;  // meshes per step (one forward over the batch)
  double learning_rate = 5e-3;
  LearningRateSchedule schedule = LearningRateSchedule::kCosine;
  int warmup_steps = 20;              // linear ramp from 0
  double final_learning_rate = 1e-4;  // cosine: the rate at the last step
  int step_every = 0;                 // step schedule: multiply by step_factor every this many steps
  double step_factor = 0.5;
  double clip_grad_norm = 1.0;  // 0: off
  // A step whose loss exceeds this many times the running mean (after 20 steps), or is not finite,
  // is skipped: one outlier batch must not inflate Adam's moments and stall the run. 0: off.
  double skip_loss_factor = 20.0;
  // This many skipped steps in a row end the run as diverged (Trainer::health): the weights
  // themselves have gone bad, every batch now looks like a spike, and no step would ever be taken
  // again. 0: never (the run goes on to its last step).
  int max_skipped_in_a_row = 50;
  double weight_decay = 0;
  int validate_every = 100;       // steps; also at the end
  int checkpoint_every = 100;     // steps; also at the end
  int log_every = 10;             // JSON log lines
  uint64_t seed = 1;              // initialisation and batch order
  int threads = 0;                // 0: every core
  double jacobian_weight = 1.0;   // deform: the NJF Jacobian MSE
  double finger_weight = 1.0;     // deform: extra vertex MSE on the finger vertices
  double rotation_degrees = 0;    // signals, hks: random rotation of the input positions, up to this angle
  int operator_eigenpairs = 128;  // eigenpairs computed per mesh when the model needs them
  LossWeighting loss_weighting = LossWeighting::kVertex;  // signals, hks: "vertex" or "area"
};

struct TrainingConfig {
  tasks::ModelTask task = tasks::ModelTask::kSignals;
  std::string name, description, version = "1";
  bool is_default = false;  // "default": the model served when a request names none for its task
  nn::ModelConfig model;
  DataConfig data;
  TrainingOptions training;
};

// `config_folder`: where a "model" path is looked up.
absl::StatusOr<TrainingConfig> parseTrainingConfig(const std::string& json, const std::string& config_folder = ".");

double learningRateAt(const TrainingOptions& o, int step);

}  // namespace meshattn::train
