// How dataset instances are drawn: instance i of train + validation + test gets its own random
// stream from (seed, i), its split from its index (the first `train`, then `validation`, then
// `test`), and its own pose and shape, so the splits never share a pose or a shape variation.
// Shared by every dataset built from a skinned character.
#pragma once

#include <cstdint>
#include <random>

#include "train/shape_variation.h"
#include "worker/cache/content_hash.h"

namespace meshattn::train {

enum class Split { kTrain, kValidation, kTest };
const char* toString(Split split);

struct InstanceSampling {
  int train = 48, validation = 8, test = 16;  // instances per split
  uint64_t seed = 1;
  PoseSamplerOptions pose;
  ShapeSamplerOptions shape;
  bool vary_shape = true;

  int total() const { return train + validation + test; }
  Split splitOf(int index) const;
  // The random stream of instance `index`; `salt` separates datasets drawn from one seed.
  std::mt19937_64 rng(int index, uint32_t salt) const;
};

// Hashes what an instance depends on: the character (rest mesh, joints) and the sampling.
void hashInstanceInputs(cache::Sha256& h, const SkinnedCharacter& c, const InstanceSampling& s);

// Instance `index`'s shape-varied character and pose, drawn from `rng` in a fixed order.
struct Instance {
  SkinnedCharacter shaped;
  Pose pose;
};
Instance drawInstance(const SkinnedCharacter& c, const InstanceSampling& s, std::mt19937_64& rng);

}  // namespace meshattn::train
