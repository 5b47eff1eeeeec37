#include "train/gltf_loader.h"

#include <cstring>
#include <fstream>
#include <functional>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>
#include <type_traits>

#include "absl/strings/str_cat.h"
#include "train/skinning_weights.h"
#include "worker/geometry/mesh_io.h"

namespace meshattn::train {

namespace {

using nlohmann::json;

struct Accessor {
  const char* data = nullptr;
  int64_t count = 0;
  int components = 1;
  int component_type = 0;
  int64_t stride = 0;
  bool normalized = false;
};

int componentsOf(const std::string& type) {
  if (type == "SCALAR") return 1;
  if (type == "VEC2") return 2;
  if (type == "VEC3") return 3;
  if (type == "VEC4") return 4;
  if (type == "MAT4") return 16;
  return 0;
}

int componentBytes(int t) {
  switch (t) {
    case 5120:
    case 5121:
      return 1;
    case 5122:
    case 5123:
      return 2;
    case 5125:
    case 5126:
      return 4;
    default:
      return 0;
  }
}

// One component of type T; normalized integers map to [0, 1] (unsigned) or [-1, 1] (signed), as
// glTF defines them.
template <typename T>
double component(const char* p, bool normalized) {
  T v;
  std::memcpy(&v, p, sizeof v);
  if constexpr (std::is_integral_v<T> && sizeof(T) < 4) {
    const double max = double(std::numeric_limits<T>::max());
    if (normalized) return std::is_signed_v<T> ? std::max(v / max, -1.0) : v / max;
  }
  return v;
}

double readComponent(const Accessor& a, int64_t element, int component_index) {
  const char* p = a.data + element * a.stride + component_index * componentBytes(a.component_type);
  switch (a.component_type) {
    case 5120:
      return component<int8_t>(p, a.normalized);
    case 5121:
      return component<uint8_t>(p, a.normalized);
    case 5122:
      return component<int16_t>(p, a.normalized);
    case 5123:
      return component<uint16_t>(p, a.normalized);
    case 5125:
      return component<uint32_t>(p, a.normalized);
    default:
      return component<float>(p, a.normalized);
  }
}

// The WebXR Hand Input joint hierarchy (wrist -> metacarpal -> proximal -> [intermediate] ->
// distal -> tip), for files that store the joints flat; empty when a name is not a WebXR joint.
std::vector<int> webxrParents(const std::vector<std::string>& names) {
  const std::vector<std::pair<std::string, std::vector<std::string>>> chains = {
      {"thumb", {"metacarpal", "phalanx-proximal", "phalanx-distal", "tip"}},
      {"index-finger", {"metacarpal", "phalanx-proximal", "phalanx-intermediate", "phalanx-distal", "tip"}},
      {"middle-finger", {"metacarpal", "phalanx-proximal", "phalanx-intermediate", "phalanx-distal", "tip"}},
      {"ring-finger", {"metacarpal", "phalanx-proximal", "phalanx-intermediate", "phalanx-distal", "tip"}},
      {"pinky-finger", {"metacarpal", "phalanx-proximal", "phalanx-intermediate", "phalanx-distal", "tip"}}};
  std::map<std::string, std::string> parent_name = {{"wrist", ""}};
  for (const auto& [finger, parts] : chains) {
    std::string previous = "wrist";
    for (const std::string& part : parts) {
      parent_name[finger + "-" + part] = previous;
      previous = finger + "-" + part;
    }
  }
  std::vector<int> parents(names.size(), -1);
  for (size_t q = 0; q < names.size(); ++q) {
    auto it = parent_name.find(names[q]);
    if (it == parent_name.end()) return {};
    if (it->second.empty()) continue;
    auto p = std::find(names.begin(), names.end(), it->second);
    if (p == names.end()) return {};
    parents[q] = int(p - names.begin());
  }
  return parents;
}

// A GLB container: its JSON chunk and its BIN chunk (empty when absent).
struct Glb {
  std::string name;  // for messages
  json j;
  std::string_view bin;
  absl::Status bad(const std::string& why) const { return absl::InvalidArgumentError(absl::StrCat(name, ": ", why)); }
};

absl::StatusOr<Glb> parseGlb(std::string_view bytes, const std::string& name) {
  Glb g;
  g.name = name;
  auto u32 = [&](size_t at) {
    uint32_t v;
    std::memcpy(&v, bytes.data() + at, 4);
    return v;
  };
  if (bytes.size() < 28 || u32(0) != 0x46546C67u) return g.bad("not a GLB file (magic 'glTF' missing)");
  if (u32(4) != 2) return g.bad(absl::StrCat("GLB version ", u32(4), ", only 2 is supported"));
  if (u32(8) > bytes.size()) return g.bad("truncated GLB (header length beyond the data)");
  const uint32_t json_len = u32(12);
  if (u32(16) != 0x4E4F534Au || 20 + size_t(json_len) > bytes.size()) return g.bad("the first GLB chunk is not JSON");
  g.j = json::parse(bytes.substr(20, json_len), nullptr, false);
  if (g.j.is_discarded()) return g.bad("the GLB JSON chunk does not parse");
  const size_t bin_at = 20 + json_len;
  if (bin_at + 8 <= bytes.size() && u32(bin_at + 4) == 0x004E4942u) {
    const uint32_t bin_len = u32(bin_at);
    if (bin_at + 8 + size_t(bin_len) > bytes.size()) return g.bad("truncated BIN chunk");
    g.bin = bytes.substr(bin_at + 8, bin_len);
  }
  return g;
}

// Accessor `index`, checked to lie within the BIN chunk. Throws json::exception on missing fields.
absl::StatusOr<Accessor> glbAccessor(const Glb& g, int index) {
  const json& a = g.j.at("accessors").at(size_t(index));
  const json& view = g.j.at("bufferViews").at(a.at("bufferView").get<size_t>());
  if (view.value("buffer", 0) != 0) return g.bad("only the GLB's own buffer is supported");
  Accessor out;
  out.count = a.at("count").get<int64_t>();
  out.components = componentsOf(a.at("type").get<std::string>());
  out.component_type = a.at("componentType").get<int>();
  out.normalized = a.value("normalized", false);
  const int64_t element = int64_t(out.components) * componentBytes(out.component_type);
  if (out.components == 0 || element == 0) return g.bad(absl::StrCat("accessor ", index, " has an unsupported type"));
  out.stride = view.value("byteStride", element);
  const int64_t offset = view.value("byteOffset", int64_t{0}) + a.value("byteOffset", int64_t{0});
  if (out.count < 0 || offset < 0 ||
      offset + (out.count > 0 ? (out.count - 1) * out.stride + element : 0) > int64_t(g.bin.size())) {
    return g.bad(absl::StrCat("accessor ", index, " reaches beyond the BIN chunk"));
  }
  out.data = g.bin.data() + offset;
  return out;
}

// The first primitive's triangle soup (file vertices, unwelded).
absl::StatusOr<geometry::SurfaceMesh> glbSoup(const Glb& g, const json& prim, const Accessor& pos) {
  const int64_t nv = pos.count;
  geometry::SurfaceMesh soup;
  soup.V.resize(nv, 3);
  for (int64_t i = 0; i < nv; ++i)
    for (int c = 0; c < 3; ++c) soup.V(i, c) = readComponent(pos, i, c);
  std::vector<int64_t> tri;
  if (prim.contains("indices")) {
    absl::StatusOr<Accessor> idx = glbAccessor(g, prim.at("indices").get<int>());
    if (!idx.ok()) return idx.status();
    for (int64_t k = 0; k < idx->count; ++k) tri.push_back(int64_t(readComponent(*idx, k, 0)));
  } else {
    for (int64_t k = 0; k < nv; ++k) tri.push_back(k);
  }
  if (tri.size() % 3 != 0 || tri.empty()) return g.bad("the index count is not a positive multiple of 3");
  soup.F.resize(Eigen::Index(tri.size() / 3), 3);
  for (size_t k = 0; k < tri.size(); ++k) {
    if (tri[k] < 0 || tri[k] >= nv)
      return g.bad(absl::StrCat("triangle ", k / 3, " references vertex ", tri[k], " of ", nv));
    soup.F(Eigen::Index(k / 3), Eigen::Index(k % 3)) = int32_t(tri[k]);
  }
  return soup;
}

// The skin's joints in file order: names, bind transforms (from the inverse bind matrices) and
// parents among the joints (from the node tree, or for flat joints from the WebXR joint names).
struct GlbSkin {
  std::vector<std::string> names;
  std::vector<Eigen::Matrix4d> ibm;
  std::vector<int> parent;
};

absl::StatusOr<GlbSkin> glbSkin(const Glb& g) {
  const json& skin = g.j.at("skins").at(0);
  const std::vector<int> joint_nodes = skin.at("joints").get<std::vector<int>>();
  const int nj = int(joint_nodes.size());
  if (nj == 0) return g.bad("the skin has no joints");
  std::vector<int> node_parent(g.j.at("nodes").size(), -1);
  for (size_t n = 0; n < g.j.at("nodes").size(); ++n) {
    for (int child : g.j.at("nodes")[n].value("children", std::vector<int>{})) node_parent.at(size_t(child)) = int(n);
  }
  GlbSkin out;
  out.ibm.assign(static_cast<size_t>(nj), Eigen::Matrix4d::Identity());
  if (skin.contains("inverseBindMatrices")) {
    absl::StatusOr<Accessor> m = glbAccessor(g, skin.at("inverseBindMatrices").get<int>());
    if (!m.ok()) return m.status();
    if (m->components != 16 || m->count != nj) return g.bad("inverseBindMatrices must be one MAT4 per joint");
    for (int q = 0; q < nj; ++q)
      for (int k = 0; k < 16; ++k) out.ibm[size_t(q)](k % 4, k / 4) = readComponent(*m, q, k);  // column major
  }
  out.parent.assign(static_cast<size_t>(nj), -1);
  for (int q = 0; q < nj; ++q) {
    for (int p = node_parent[size_t(joint_nodes[size_t(q)])]; p >= 0; p = node_parent[size_t(p)]) {
      auto it = std::find(joint_nodes.begin(), joint_nodes.end(), p);
      if (it != joint_nodes.end()) {
        out.parent[size_t(q)] = int(it - joint_nodes.begin());
        break;
      }
    }
  }
  for (int q = 0; q < nj; ++q) {
    out.names.push_back(g.j.at("nodes").at(size_t(joint_nodes[size_t(q)])).value("name", absl::StrCat("joint", q)));
  }
  if (std::all_of(out.parent.begin(), out.parent.end(), [](int p) { return p < 0; }) && nj > 1) {
    // Flat joints (the WebXR hand): the hierarchy comes from the WebXR joint names.
    std::vector<int> by_name = webxrParents(out.names);
    if (by_name.empty()) return g.bad("the skin's joints have no hierarchy and are not WebXR hand joints");
    out.parent = by_name;
  }
  return out;
}

// The character's joints parents first (depth order); `position` maps a skin joint to its index.
std::vector<Joint> orderedJoints(const GlbSkin& skin, std::vector<int>& position) {
  const int nj = int(skin.parent.size());
  std::vector<int> depth(static_cast<size_t>(nj), 0), order(static_cast<size_t>(nj));
  for (int q = 0; q < nj; ++q)
    for (int p = skin.parent[size_t(q)]; p >= 0; p = skin.parent[size_t(p)]) ++depth[size_t(q)];
  for (int q = 0; q < nj; ++q) order[size_t(q)] = q;
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return depth[size_t(a)] < depth[size_t(b)]; });
  position.assign(static_cast<size_t>(nj), 0);
  for (int k = 0; k < nj; ++k) position[size_t(order[size_t(k)])] = k;
  std::vector<Joint> joints;
  for (int k = 0; k < nj; ++k) {
    const int q = order[size_t(k)];
    Joint joint;
    joint.name = skin.names[size_t(q)];
    joint.parent = skin.parent[size_t(q)] < 0 ? -1 : position[size_t(skin.parent[size_t(q)])];
    joint.bind_global = skin.ibm[size_t(q)].inverse();
    joints.push_back(joint);
  }
  return joints;
}

absl::StatusOr<SkinnedCharacter> glbCharacter(const Glb& g) {
  const json& prim = g.j.at("meshes").at(0).at("primitives").at(0);
  if (prim.value("mode", 4) != 4) return g.bad("the first primitive is not a triangle list");
  const json& attrs = prim.at("attributes");
  for (const char* key : {"POSITION", "JOINTS_0", "WEIGHTS_0"}) {
    if (!attrs.contains(key)) return g.bad(absl::StrCat("the mesh has no ", key, " attribute"));
  }
  absl::StatusOr<Accessor> pos = glbAccessor(g, attrs.at("POSITION").get<int>());
  absl::StatusOr<Accessor> jnt = glbAccessor(g, attrs.at("JOINTS_0").get<int>());
  absl::StatusOr<Accessor> wgt = glbAccessor(g, attrs.at("WEIGHTS_0").get<int>());
  for (const auto* a : {&pos, &jnt, &wgt}) {
    if (!a->ok()) return a->status();
  }
  if (pos->components != 3 || jnt->components != 4 || wgt->components != 4 || jnt->count != pos->count ||
      wgt->count != pos->count) {
    return g.bad("POSITION, JOINTS_0 and WEIGHTS_0 must be VEC3, VEC4, VEC4 of one count");
  }
  absl::StatusOr<geometry::SurfaceMesh> soup = glbSoup(g, prim, *pos);
  if (!soup.ok()) return soup.status();
  absl::StatusOr<GlbSkin> skin = glbSkin(g);
  if (!skin.ok()) return skin.status();
  SkinnedCharacter c;
  c.name = g.name;
  std::vector<int> position;
  c.joints = orderedJoints(*skin, position);
  const int nj = int(position.size());
  // Raw weights per file vertex, then weld.
  std::vector<std::vector<std::pair<int, double>>> raw(static_cast<size_t>(pos->count));
  for (int64_t i = 0; i < pos->count; ++i) {
    for (int k = 0; k < 4; ++k) {
      const double w = readComponent(*wgt, i, k);
      const int q = int(readComponent(*jnt, i, k));
      if (w <= 0) continue;
      if (q < 0 || q >= nj) return g.bad(absl::StrCat("vertex ", i, " has weight on joint ", q, " of ", nj));
      raw[size_t(i)].push_back({position[size_t(q)], w});
    }
  }
  setWeldedRest(c, *soup, raw);
  if (absl::Status s = validateCharacter(c); !s.ok()) return s;
  return c;
}

}  // namespace

absl::StatusOr<SkinnedCharacter> glbCharacterFromBytes(std::string_view bytes, const std::string& name) {
  absl::StatusOr<Glb> glb = parseGlb(bytes, name);
  if (!glb.ok()) return glb.status();
  try {
    return glbCharacter(*glb);
  } catch (const json::exception& e) {
    return glb->bad(absl::StrCat("malformed glTF JSON: ", e.what()));
  }
}

absl::StatusOr<SkinnedCharacter> loadGlbCharacter(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat("cannot read ", path));
  std::stringstream s;
  s << in.rdbuf();
  return glbCharacterFromBytes(s.str(), path);
}

}  // namespace meshattn::train
