#include "train/trainer.h"

#include <torch/torch.h>

#include <chrono>
#include <filesystem>
#include <numeric>
#include <random>
#include <sstream>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "train/skinned_character.h"
#include "train/training_loss.h"
#include "worker/storage/atomic_file.h"

namespace meshattn::train {
namespace {

std::vector<torch::Tensor> stateTensors(nn::MeshModel& m) {
  std::vector<torch::Tensor> out;
  for (const auto& p : m->named_parameters()) out.push_back(p.value());
  for (const auto& b : m->named_buffers()) out.push_back(b.value());
  return out;
}

uint64_t mix(uint64_t seed, uint64_t a, uint64_t b) {
  uint64_t x = seed * 0x9E3779B97F4A7C15ull ^ (a + 0x632BE59BD9B4E019ull) * 0xBF58476D1CE4E5B9ull ^
               (b + 1) * 0x94D049BB133111EBull;
  x ^= x >> 31;
  return x;
}

}  // namespace

Trainer::Trainer(const TrainingConfig& config, nn::MeshModel model, const TrainingSets& sets)
    : config_(config), model_(std::move(model)), sets_(sets) {
  const TrainingOptions& o = config_.training;
  optimizer_ = std::make_unique<torch::optim::Adam>(
      model_->parameters(), torch::optim::AdamOptions(o.learning_rate).weight_decay(o.weight_decay));
}

std::vector<size_t> Trainer::batchIndices(int s) const {
  const size_t n = sets_.train.size();
  const size_t b = size_t(config_.training.batch_meshes);
  std::vector<size_t> out;
  std::vector<size_t> perm;
  size_t perm_epoch = SIZE_MAX;
  for (size_t k = 0; k < std::min(b, n); ++k) {
    const size_t position = size_t(s) * std::min(b, n) + k;
    const size_t epoch = position / n;
    if (epoch != perm_epoch) {
      perm.resize(n);
      std::iota(perm.begin(), perm.end(), size_t(0));
      std::mt19937_64 rng(mix(config_.training.seed, 0xBA7C4, epoch));
      std::shuffle(perm.begin(), perm.end(), rng);
      perm_epoch = epoch;
    }
    out.push_back(perm[position % n]);
  }
  return out;
}

std::vector<nn::ModelInput> Trainer::inputs(const std::vector<const TrainingExample*>& examples, int s,
                                            bool augment) const {
  std::vector<nn::ModelInput> batch;
  const double max_angle = config_.training.rotation_degrees * M_PI / 180.0;
  for (size_t k = 0; k < examples.size(); ++k) {
    const TrainingExample& e = *examples[k];
    nn::ModelInput in = modelInput(e);
    if (augment && max_angle > 0 && config_.model.input == nn::InputFeatures::kXyz &&
        config_.model.head != nn::HeadType::kNjf) {
      std::mt19937_64 rng(mix(config_.training.seed, uint64_t(s), k + 1000));
      std::normal_distribution<double> gauss;
      Eigen::Vector3d axis(gauss(rng), gauss(rng), gauss(rng));
      axis.normalize();
      const double angle = std::uniform_real_distribution<double>(0.0, max_angle)(rng);
      const Eigen::Matrix3d R = axisAngleMatrix(axis * angle);
      in.features = torch::matmul(e.input.features, nn::toTensor(R).t());
    }
    batch.push_back(in);
  }
  return batch;
}

StepReport Trainer::step() {
  const auto start = std::chrono::steady_clock::now();
  const int s = steps_taken_;
  StepReport r;
  r.step = s;
  r.learning_rate = learningRateAt(config_.training, s);
  for (auto& group : optimizer_->param_groups()) {
    static_cast<torch::optim::AdamOptions&>(group.options()).lr(r.learning_rate);
  }
  std::vector<const TrainingExample*> examples;
  for (size_t i : batchIndices(s)) examples.push_back(&sets_.train[i]);
  model_->train();
  optimizer_->zero_grad();
  const std::vector<nn::ModelOutput> out = model_->forward(inputs(examples, s, true));
  torch::Tensor total = torch::zeros({});
  for (size_t k = 0; k < examples.size(); ++k) {
    LossTerms t = exampleLoss(config_, *examples[k], out[k]);
    total = total + t.total;
    for (const auto& [name, v] : t.parts) r.parts[name] += v / double(examples.size());
  }
  total = total / double(examples.size());
  r.loss = total.item<double>();
  const double factor = config_.training.skip_loss_factor;
  r.skipped = !std::isfinite(r.loss) || (factor > 0 && losses_seen_ >= 20 && r.loss > factor * loss_mean_);
  if (r.skipped) {
    ++skipped_;
    if (skipped_in_a_row_++ == 0) {
      streak_start_ = s;
      streak_loss_ = r.loss;
      streak_mean_ = loss_mean_;
    }
  } else {
    skipped_in_a_row_ = 0;
    total.backward();
    const double max_norm = config_.training.clip_grad_norm;
    r.gradient_norm = torch::nn::utils::clip_grad_norm_(model_->parameters(),
                                                        max_norm > 0 ? max_norm : std::numeric_limits<double>::max());
    optimizer_->step();
    ++losses_seen_;
    loss_mean_ += (r.loss - loss_mean_) / double(std::min(losses_seen_, 50));
  }
  r.meshes = int(examples.size());
  ++steps_taken_;
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  seconds_ += r.seconds;
  step_seconds_ += r.seconds;
  meshes_seen_ += r.meshes;
  return r;
}

absl::Status Trainer::health() const {
  if (!diverged()) return absl::OkStatus();
  const std::string loss = std::isfinite(streak_loss_)
                               ? absl::StrFormat("loss %.4g, %.0fx the running mean %.4g", streak_loss_,
                                                 streak_loss_ / streak_mean_, streak_mean_)
                               : absl::StrFormat("a loss that is not finite (running mean %.4g)", streak_mean_);
  const std::string best =
      best_step_ >= 0 ? absl::StrFormat("the best validation loss, %.4g, was at step %d", best_loss_, best_step_)
                      : std::string("no validation ran before it");
  return absl::AbortedError(absl::StrFormat(
      "training diverged: %d steps in a row skipped, from step %d on (%s; training.skip_loss_factor %g); %s; "
      "lower training.learning_rate or lengthen training.warmup_steps",
      skipped_in_a_row_, streak_start_ + 1, loss, config_.training.skip_loss_factor, best));
}

ValidationReport Trainer::validate() {
  const auto start = std::chrono::steady_clock::now();
  torch::NoGradGuard no_grad;
  model_->eval();
  ValidationReport r;
  r.step = steps_taken_;
  const size_t n = sets_.validation.size();
  for (const TrainingExample& e : sets_.validation) {
    const std::vector<nn::ModelOutput> out = model_->forward(inputs({&e}, 0, false));
    LossTerms t = exampleLoss(config_, e, out[0]);
    r.loss += t.total.item<double>() / double(n);
    for (const auto& [name, v] : t.parts) r.parts[name] += v / double(n);
  }
  if (r.loss < best_loss_) {
    best_loss_ = r.loss;
    best_step_ = steps_taken_;
    best_.clear();
    for (const torch::Tensor& t : stateTensors(model_)) best_.push_back(t.detach().clone());
    r.best = true;
  }
  seconds_ += std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return r;
}

nn::MeshModel Trainer::bestModel() {
  if (!best_.empty()) {
    torch::NoGradGuard no_grad;
    std::vector<torch::Tensor> now = stateTensors(model_);
    for (size_t i = 0; i < now.size(); ++i) now[i].copy_(best_[i]);
  }
  model_->eval();
  return model_;
}

absl::Status Trainer::saveCheckpoint(const std::string& path) {
  try {
    torch::serialize::OutputArchive archive, weights, adam, best;
    model_->save(weights);
    optimizer_->save(adam);
    for (size_t i = 0; i < best_.size(); ++i) best.write(std::to_string(i), best_[i]);
    archive.write("model", weights);
    archive.write("optimizer", adam);
    archive.write("best", best);
    archive.write("state", torch::tensor({int64_t(steps_taken_), int64_t(best_step_), int64_t(best_.size())}));
    archive.write("best_loss", torch::tensor({best_loss_}, torch::kFloat64));
    archive.write("seconds", torch::tensor({seconds_, step_seconds_, double(meshes_seen_), loss_mean_,
                                            double(losses_seen_), double(skipped_)},
                                           torch::kFloat64));
    archive.write(
        "config",
        torch::tensor(std::vector<int64_t>{int64_t(std::hash<std::string>{}(nn::modelConfigToJson(config_.model)))}));
    std::ostringstream bytes(std::ios::binary);
    archive.save_to(bytes);
    if (absl::Status s = storage::writeFileAtomically(path, bytes.str()); !s.ok()) return s;
  } catch (const std::exception& e) {
    return absl::InternalError(absl::StrCat("cannot write the checkpoint ", path, ": ", e.what()));
  }
  return absl::OkStatus();
}

absl::Status Trainer::loadCheckpoint(const std::string& path) {
  if (!std::filesystem::exists(path)) return absl::NotFoundError(absl::StrCat("no checkpoint at ", path));
  try {
    torch::serialize::InputArchive archive, weights, adam, best;
    archive.load_from(path);
    torch::Tensor state, best_loss, config_hash, seconds;
    archive.read("config", config_hash);
    if (config_hash.item<int64_t>() != int64_t(std::hash<std::string>{}(nn::modelConfigToJson(config_.model)))) {
      return absl::InvalidArgumentError(absl::StrCat("checkpoint ", path, " is of another model config"));
    }
    archive.read("model", weights);
    archive.read("optimizer", adam);
    archive.read("best", best);
    archive.read("state", state);
    archive.read("best_loss", best_loss);
    archive.read("seconds", seconds);
    model_->load(weights);
    optimizer_->load(adam);
    steps_taken_ = int(state[0].item<int64_t>());
    best_step_ = int(state[1].item<int64_t>());
    best_.assign(size_t(state[2].item<int64_t>()), torch::Tensor());
    for (size_t i = 0; i < best_.size(); ++i) best.read(std::to_string(i), best_[i]);
    best_loss_ = best_loss.item<double>();
    seconds_ = seconds[0].item<double>();
    step_seconds_ = seconds[1].item<double>();
    meshes_seen_ = int64_t(seconds[2].item<double>());
    loss_mean_ = seconds[3].item<double>();
    losses_seen_ = int(seconds[4].item<double>());
    skipped_ = int(seconds[5].item<double>());
  } catch (const c10::Error& e) {
    return absl::InvalidArgumentError(
        absl::StrCat("checkpoint ", path, " cannot be loaded: ", e.what_without_backtrace()));
  }
  return absl::OkStatus();
}

}  // namespace meshattn::train
