#include "train/instance_sampling.h"

namespace meshattn::train {

const char* toString(Split s) {
  switch (s) {
    case Split::kTrain:
      return "train";
    case Split::kValidation:
      return "validation";
    case Split::kTest:
      return "test";
  }
  return "?";
}

Split InstanceSampling::splitOf(int index) const {
  return index < train ? Split::kTrain : index < train + validation ? Split::kValidation : Split::kTest;
}

std::mt19937_64 InstanceSampling::rng(int index, uint32_t salt) const {
  std::seed_seq seq{uint32_t(seed), uint32_t(seed >> 32), uint32_t(index), salt};
  return std::mt19937_64(seq);
}

void hashInstanceInputs(cache::Sha256& h, const SkinnedCharacter& c, const InstanceSampling& s) {
  h.update(c.rest.V.data(), c.rest.V.size() * sizeof(double));
  h.update(c.rest.F.data(), c.rest.F.size() * sizeof(int32_t));
  for (const Joint& j : c.joints) h.update(j.bind_global.data(), 16 * sizeof(double)).updateValue(j.parent);
  h.updateValue(s.train).updateValue(s.validation).updateValue(s.test).updateValue(s.seed);
  h.updateValue(s.pose.max_angle_radians).updateValue(s.pose.rotate_root);
  h.updateValue(s.shape.bone_length).updateValue(s.shape.thickness).updateValue(s.shape.anisotropic);
  h.updateValue(s.vary_shape);
  if (s.pose.min_angle_radians != 0) h.updateValue(s.pose.min_angle_radians);  // keys of older caches unchanged
}

Instance drawInstance(const SkinnedCharacter& c, const InstanceSampling& s, std::mt19937_64& rng) {
  Instance i{s.vary_shape ? applyShape(c, randomShape(c, rng, s.shape)) : c, {}};
  i.pose = randomPose(i.shaped, rng, s.pose);
  return i;
}

}  // namespace meshattn::train
