#include "train/signal_targets.h"

#include <cstring>
#include <filesystem>

#include "absl/strings/str_cat.h"
#include "train/dataset_file.h"
#include "worker/cache/checksummed_file.h"
#include "worker/cache/content_hash.h"
#include "worker/cache/operator_cache.h"
#include "worker/geometry/operator_set.h"

namespace meshattn::train {
namespace {

constexpr char kMagic[8] = {'M', 'A', 'S', 'I', 'G', 'T', 'G', '1'};
constexpr std::string_view kMagicView(kMagic, sizeof kMagic);

Eigen::MatrixXd computeTargets(const geometry::SurfaceMesh& rest, int k, int block_size) {
  geometry::OperatorOptions ops;
  ops.vertex_operators = false;
  ops.eigen.k = k;
  ops.eigen.block_size = block_size;
  return geometry::computeOperators(rest, ops).eigenbasis.vectors;
}

}  // namespace

std::string signalTargetsPath(const std::string& folder, const geometry::SurfaceMesh& rest, int k) {
  const std::string digest = cache::toHex(cache::meshDigest(rest)).substr(0, 16);
  return (std::filesystem::path(folder) / absl::StrCat(digest, "-k", k, ".targets")).string();
}

absl::StatusOr<SignalTargets> signalTargets(const std::string& folder, const geometry::SurfaceMesh& rest, int k,
                                            int block_size) {
  SignalTargets t;
  if (folder.empty()) {
    t.vectors = computeTargets(rest, k, block_size);
    t.computed = true;
    return t;
  }
  const std::string path = signalTargetsPath(folder, rest, k);
  const cache::Digest digest = cache::meshDigest(rest);
  absl::StatusOr<std::string> payload = cache::readChecksummedFile(path, kMagicView, &t.sha256);
  if (payload.status().code() == absl::StatusCode::kNotFound) {
    t.vectors = computeTargets(rest, k, block_size);
    t.computed = true;
    DatasetWriter w;
    for (uint8_t b : digest) w.put(b);
    w.put(int32_t(k));
    w.putMatrix(t.vectors);
    if (absl::Status s = cache::writeChecksummedFile(path, kMagicView, w.bytes(), &t.sha256); !s.ok()) return s;
    return t;
  }
  if (!payload.ok()) return payload.status();
  DatasetReader r(*payload);
  cache::Digest stored{};
  for (uint8_t& b : stored) b = r.get<uint8_t>();
  const int32_t stored_k = r.get<int32_t>();
  r.getMatrix(&t.vectors);
  if (!r.ok() || !r.done()) return absl::DataLossError(absl::StrCat(path, " has a malformed payload"));
  if (stored != digest) return absl::InvalidArgumentError(absl::StrCat(path, " holds the targets of another mesh"));
  if (stored_k != k || t.vectors.cols() != k || t.vectors.rows() != rest.numVertices()) {
    return absl::InvalidArgumentError(absl::StrCat(path, " holds ", t.vectors.rows(), " x ", t.vectors.cols(),
                                                   " targets; the template needs ", rest.numVertices(), " x ", k));
  }
  return t;
}

}  // namespace meshattn::train
