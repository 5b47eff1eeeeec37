#include "worker/cache/upload_map.h"

#include <cstdint>
#include <cstring>

#include "absl/strings/str_cat.h"
#include "worker/cache/checksummed_file.h"
#include "worker/cache/content_hash.h"

namespace meshattn::cache {
namespace {

constexpr std::string_view kMagic = "MAUPLD02";
constexpr size_t kIdChars = 64;
constexpr uint64_t kMaxCount = uint64_t{1} << 40;

// How a map is stored: most uploads keep every vertex and face where it was, so an identity map
// is a count alone; others are 32-bit (what the upload limits allow) or, past that, 64-bit rows.
enum Form : uint8_t { kIdentity = 0, kInt32 = 1, kInt64 = 2 };

absl::Status corrupt(std::string_view what) {
  return absl::DataLossError(absl::StrCat(std::string(what), " is corrupt: its sizes do not match its length"));
}

void appendRaw(std::string& out, const void* data, size_t bytes) { out.append(static_cast<const char*>(data), bytes); }

void appendMap(std::string& out, const std::vector<int64_t>& v) {
  const uint64_t n = v.size();
  appendRaw(out, &n, 8);
  bool identity = true, narrow = true;
  for (size_t i = 0; i < v.size(); ++i) {
    identity = identity && v[i] == int64_t(i);
    narrow = narrow && v[i] >= INT32_MIN && v[i] <= INT32_MAX;
  }
  const uint8_t form = identity ? kIdentity : narrow ? kInt32 : kInt64;
  out.push_back(char(form));
  if (form == kInt64) appendRaw(out, v.data(), v.size() * 8);
  if (form == kInt32) {
    for (int64_t x : v) {
      const int32_t y = int32_t(x);
      appendRaw(out, &y, 4);
    }
  }
}

// Reads the payload front to back; every read checks the bytes left.
struct Reader {
  std::string_view rest;
  bool ok = true;
  template <typename T>
  T value() {
    T x{};
    if (rest.size() < sizeof(T)) {
      ok = false;
      return x;
    }
    std::memcpy(&x, rest.data(), sizeof(T));
    rest.remove_prefix(sizeof(T));
    return x;
  }
  std::vector<int64_t> map() {
    const uint64_t n = value<uint64_t>();
    const uint8_t form = value<uint8_t>();
    std::vector<int64_t> v;
    const uint64_t width = form == kInt32 ? 4 : form == kInt64 ? 8 : 0;
    if (!ok || n > kMaxCount || form > kInt64 || n * width > rest.size()) {
      ok = false;
      return v;
    }
    v.resize(n);
    for (uint64_t i = 0; i < n; ++i)
      v[i] = form == kIdentity ? int64_t(i) : form == kInt32 ? value<int32_t>() : value<int64_t>();
    return v;
  }
};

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
  appendMap(b, m.vertex_map);
  appendMap(b, m.face_map);
  appendMap(b, m.triangle_face);
  const uint64_t names = m.skin.joint_names.size();
  appendRaw(b, &names, 8);
  for (const std::string& name : m.skin.joint_names) {
    const uint64_t n = name.size();
    appendRaw(b, &n, 8);
    b.append(name);
  }
  if (names > 0) {
    appendRaw(b, m.skin.joints.data(), m.skin.joints.size() * sizeof(int32_t));
    appendRaw(b, m.skin.weights.data(), m.skin.weights.size() * sizeof(float));
  }
  return sealChecksummed(kMagic, b);
}

absl::StatusOr<UploadMap> decodeUploadMap(std::string_view bytes, std::string_view what) {
  absl::StatusOr<std::string_view> payload = unsealChecksummed(bytes, kMagic, what);
  if (!payload.ok()) return payload.status();
  if (payload->size() < kIdChars) return corrupt(what);
  UploadMap m;
  m.mesh_id.assign(payload->data(), kIdChars);
  Reader r{payload->substr(kIdChars)};
  m.vertex_map = r.map();
  m.face_map = r.map();
  m.triangle_face = r.map();
  const uint64_t names = r.value<uint64_t>();
  if (!r.ok || names > r.rest.size() / 8) return corrupt(what);
  for (uint64_t k = 0; k < names; ++k) {
    const uint64_t n = r.value<uint64_t>();
    if (!r.ok || n > r.rest.size()) return corrupt(what);
    m.skin.joint_names.emplace_back(r.rest.substr(0, n));
    r.rest.remove_prefix(n);
  }
  const uint64_t slots = names > 0 ? 4 * m.vertex_map.size() : 0;
  if (r.rest.size() != slots * 8) return corrupt(what);
  m.skin.joints.resize(slots);
  m.skin.weights.resize(slots);
  std::memcpy(m.skin.joints.data(), r.rest.data(), slots * 4);
  std::memcpy(m.skin.weights.data(), r.rest.data() + slots * 4, slots * 4);
  return m;
}

std::string uploadId(std::string_view encoded) { return toHex(sha256(encoded)); }

}  // namespace meshattn::cache
