#include "worker/cache/upload_map.h"

#include <cstring>

#include "absl/strings/str_cat.h"
#include "worker/cache/checksummed_file.h"
#include "worker/cache/content_hash.h"

namespace meshattn::cache {
namespace {

constexpr std::string_view kMagic = "MAUPLD01";
constexpr size_t kIdChars = 64;

absl::Status corrupt(std::string_view what) {
  return absl::DataLossError(absl::StrCat(std::string(what), " is corrupt: its sizes do not match its length"));
}

void appendVector(std::string& out, const std::vector<int64_t>& v) {
  out.append(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(int64_t));
}

}  // namespace

std::vector<int64_t> UploadMap::firstUploadedVertex(int64_t stored_vertices) const {
  std::vector<int64_t> first(static_cast<size_t>(stored_vertices), -1);
  for (size_t v = vertex_map.size(); v-- > 0;) {
    const int64_t row = vertex_map[v];
    if (row >= 0 && row < stored_vertices) first[row] = int64_t(v);
  }
  return first;
}

std::string encodeUploadMap(const UploadMap& m) {
  std::string b;
  std::string id = m.mesh_id;
  id.resize(kIdChars, '0');
  b.append(id);
  const uint64_t sizes[3] = {m.vertex_map.size(), m.face_map.size(), m.triangle_face.size()};
  b.append(reinterpret_cast<const char*>(sizes), sizeof sizes);
  appendVector(b, m.vertex_map);
  appendVector(b, m.face_map);
  appendVector(b, m.triangle_face);
  const uint64_t names = m.skin.joint_names.size();
  b.append(reinterpret_cast<const char*>(&names), 8);
  for (const std::string& name : m.skin.joint_names) {
    const uint64_t n = name.size();
    b.append(reinterpret_cast<const char*>(&n), 8);
    b.append(name);
  }
  if (names > 0) {
    b.append(reinterpret_cast<const char*>(m.skin.joints.data()), m.skin.joints.size() * sizeof(int32_t));
    b.append(reinterpret_cast<const char*>(m.skin.weights.data()), m.skin.weights.size() * sizeof(float));
  }
  return sealChecksummed(kMagic, b);
}

absl::StatusOr<UploadMap> decodeUploadMap(std::string_view bytes, std::string_view what) {
  absl::StatusOr<std::string_view> payload = unsealChecksummed(bytes, kMagic, what);
  if (!payload.ok()) return payload.status();
  const std::string_view b = *payload;
  uint64_t sizes[3] = {0, 0, 0};
  if (b.size() >= kIdChars + sizeof sizes) std::memcpy(sizes, b.data() + kIdChars, sizeof sizes);
  const uint64_t limit = uint64_t{1} << 40;
  const uint64_t fixed = kIdChars + sizeof sizes;
  if (b.size() < fixed || sizes[0] > limit || sizes[1] > limit || sizes[2] > limit ||
      b.size() < fixed + 8 * (sizes[0] + sizes[1] + sizes[2]) + 8) {
    return corrupt(what);
  }
  UploadMap m;
  m.mesh_id.assign(b.data(), kIdChars);
  const char* p = b.data() + fixed;
  const char* const end = b.data() + b.size();
  for (auto [v, n] : {std::pair{&m.vertex_map, sizes[0]}, {&m.face_map, sizes[1]}, {&m.triangle_face, sizes[2]}}) {
    v->resize(n);
    std::memcpy(v->data(), p, n * sizeof(int64_t));
    p += n * sizeof(int64_t);
  }
  uint64_t names = 0;
  std::memcpy(&names, p, 8);
  p += 8;
  if (names > uint64_t(end - p) / 8) return corrupt(what);
  for (uint64_t k = 0; k < names; ++k) {
    uint64_t n = 0;
    if (end - p < 8) return corrupt(what);
    std::memcpy(&n, p, 8);
    p += 8;
    if (n > uint64_t(end - p)) return corrupt(what);
    m.skin.joint_names.emplace_back(p, n);
    p += n;
  }
  const uint64_t slots = names > 0 ? 4 * sizes[0] : 0;
  if (uint64_t(end - p) != slots * 8) return corrupt(what);
  m.skin.joints.resize(slots);
  m.skin.weights.resize(slots);
  std::memcpy(m.skin.joints.data(), p, slots * 4);
  std::memcpy(m.skin.weights.data(), p + slots * 4, slots * 4);
  return m;
}

std::string uploadId(std::string_view encoded) { return toHex(sha256(encoded)); }

}  // namespace meshattn::cache
