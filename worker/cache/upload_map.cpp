#include "worker/cache/upload_map.h"

#include <cstring>

#include "absl/strings/str_cat.h"
#include "worker/cache/checksummed_file.h"
#include "worker/cache/content_hash.h"

namespace meshattn::cache {
namespace {

constexpr std::string_view kMagic = "MAUPLD01";
constexpr size_t kIdChars = 64;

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
  return sealChecksummed(kMagic, b);
}

absl::StatusOr<UploadMap> decodeUploadMap(std::string_view bytes, std::string_view what) {
  absl::StatusOr<std::string_view> payload = unsealChecksummed(bytes, kMagic, what);
  if (!payload.ok()) return payload.status();
  const std::string_view b = *payload;
  uint64_t sizes[3] = {0, 0, 0};
  if (b.size() >= kIdChars + sizeof sizes) std::memcpy(sizes, b.data() + kIdChars, sizeof sizes);
  const uint64_t limit = uint64_t{1} << 40;
  if (b.size() < kIdChars + sizeof sizes || sizes[0] > limit || sizes[1] > limit || sizes[2] > limit ||
      b.size() != kIdChars + sizeof sizes + 8 * (sizes[0] + sizes[1] + sizes[2])) {
    return absl::DataLossError(absl::StrCat(std::string(what), " is corrupt: its sizes do not match its length"));
  }
  UploadMap m;
  m.mesh_id.assign(b.data(), kIdChars);
  const char* p = b.data() + kIdChars + sizeof sizes;
  for (auto [v, n] : {std::pair{&m.vertex_map, sizes[0]}, {&m.face_map, sizes[1]}, {&m.triangle_face, sizes[2]}}) {
    v->resize(n);
    std::memcpy(v->data(), p, n * sizeof(int64_t));
    p += n * sizeof(int64_t);
  }
  return m;
}

std::string uploadId(std::string_view encoded) { return toHex(sha256(encoded)); }

}  // namespace meshattn::cache
