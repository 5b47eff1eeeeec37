// glTF 2.0 (JSON with embedded buffers, or GLB) into a polygon soup, with TinyGLTF (Debian's
// libtinygltf) for the container and our own checks for everything we read from it.
//
// Every mesh primitive of the default scene (the first scene when none is named; every node when
// the file has no scene) with mode TRIANGLES, TRIANGLE_STRIP or TRIANGLE_FAN becomes triangles,
// with its node's world transform applied (a mirroring transform reverses the winding, as glTF
// asks); points and lines are skipped. A mesh instanced by several nodes appears once per node.
// No file is ever read: the filesystem callbacks refuse every external URI (a buffer that names
// one is an error, an image that names one is ignored) and images are never decoded. On request
// the skins' JOINTS_0 / WEIGHTS_0 come along (bind pose positions; skinning is not applied).
#include <tiny_gltf.h>

#include <Eigen/Dense>
#include <cstring>
#include <map>

#include "absl/strings/str_cat.h"
#include "worker/geometry/mesh_parsers.h"

namespace meshattn::geometry {

namespace {

absl::Status invalid(const std::string& what) { return absl::InvalidArgumentError(what); }

bool refuseFileExists(const std::string&, void*) { return false; }
std::string keepPath(const std::string& path, void*) { return path; }
bool refuseRead(std::vector<unsigned char>*, std::string* err, const std::string& path, void*) {
  if (err) *err = "external URIs are not read (" + path.substr(0, 60) + ")";
  return false;
}
bool refuseWrite(std::string* err, const std::string&, const std::vector<unsigned char>&, void*) {
  if (err) *err = "writing is not supported";
  return false;
}
// Images are never decoded: a mesh upload needs none of them.
bool skipImage(tinygltf::Image*, const int, std::string*, std::string*, int, int, const unsigned char*, int, void*) {
  return true;
}

// The node's local transform: its matrix, or T * R * S.
Eigen::Matrix4d localTransform(const tinygltf::Node& node) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  if (node.matrix.size() == 16) {
    for (int c = 0; c < 4; ++c)
      for (int r = 0; r < 4; ++r) m(r, c) = node.matrix[4 * c + r];  // column-major
    return m;
  }
  if (node.scale.size() == 3) m = Eigen::Vector4d(node.scale[0], node.scale[1], node.scale[2], 1).asDiagonal();
  if (node.rotation.size() == 4) {
    const Eigen::Quaterniond q(node.rotation[3], node.rotation[0], node.rotation[1], node.rotation[2]);
    Eigen::Matrix4d r = Eigen::Matrix4d::Identity();
    r.topLeftCorner<3, 3>() = q.normalized().toRotationMatrix();
    m = r * m;
  }
  if (node.translation.size() == 3) {
    Eigen::Matrix4d t = Eigen::Matrix4d::Identity();
    t.topRightCorner<3, 1>() = Eigen::Vector3d(node.translation[0], node.translation[1], node.translation[2]);
    m = t * m;
  }
  return m;
}

// Reads accessors after checking that every element lies inside its buffer.
class AccessorReader {
 public:
  explicit AccessorReader(const tinygltf::Model& model) : model_(model) {}

  // The byte address of element `i` and its stride; an error naming the accessor if any element
  // of it falls outside its buffer or its layout is not `components` x `component_bytes`.
  absl::Status check(int index, int components, const std::string& what) {
    if (index < 0 || index >= static_cast<int>(model_.accessors.size())) {
      return invalid(absl::StrCat(what, " names accessor ", index, ", which does not exist"));
    }
    const tinygltf::Accessor& a = model_.accessors[index];
    if (a.sparse.isSparse)
      return invalid(absl::StrCat(what, " (accessor ", index, ") is sparse, which is not supported"));
    if (tinygltf::GetNumComponentsInType(static_cast<uint32_t>(a.type)) != components) {
      return invalid(absl::StrCat(what, " (accessor ", index, ") has ",
                                  tinygltf::GetNumComponentsInType(static_cast<uint32_t>(a.type)),
                                  " components per element, expected ", components));
    }
    if (a.bufferView < 0 || a.bufferView >= static_cast<int>(model_.bufferViews.size())) {
      return invalid(absl::StrCat(what, " (accessor ", index, ") has no buffer view"));
    }
    const tinygltf::BufferView& view = model_.bufferViews[a.bufferView];
    if (view.buffer < 0 || view.buffer >= static_cast<int>(model_.buffers.size())) {
      return invalid(
          absl::StrCat(what, " (accessor ", index, ") names buffer ", view.buffer, ", which does not exist"));
    }
    const int element = tinygltf::GetComponentSizeInBytes(static_cast<uint32_t>(a.componentType));
    if (element <= 0) return invalid(absl::StrCat(what, " (accessor ", index, ") has an unknown component type"));
    const uint64_t size = model_.buffers[view.buffer].data.size();
    const uint64_t stride = view.byteStride > 0 ? view.byteStride : uint64_t(element) * components;
    const uint64_t first = uint64_t(view.byteOffset) + a.byteOffset;
    const uint64_t bytes = uint64_t(element) * components;
    const uint64_t count = a.count;
    // Inside the view and the buffer: first + stride * (count - 1) + bytes <= both ends.
    const uint64_t view_end = uint64_t(view.byteOffset) + view.byteLength;
    if (count > 0 && (stride < bytes || count > (uint64_t(1) << 40) ||
                      first + stride * (count - 1) + bytes > view_end || view_end > size)) {
      return invalid(absl::StrCat(what, " (accessor ", index, ") of ", count, " elements lies outside its buffer of ",
                                  size, " bytes"));
    }
    base_ = model_.buffers[view.buffer].data.data() + first;
    stride_ = stride;
    return absl::OkStatus();
  }
  const unsigned char* element(uint64_t i) const { return base_ + stride_ * i; }

 private:
  const tinygltf::Model& model_;
  const unsigned char* base_ = nullptr;
  uint64_t stride_ = 0;
};

class SoupWriter {
 public:
  SoupWriter(const tinygltf::Model& model, const MeshLimits& limits, const CheckPoint& check, bool keep_skin)
      : model_(model), limits_(limits), check_(check), keep_skin_(keep_skin) {}

  // The node and its descendants, depth first with an explicit stack (a deep hierarchy cannot
  // exhaust the call stack). glTF's nodes form disjoint trees: a node reached twice (a cycle, or
  // a child of two parents) is refused, which also bounds the walk by the node count.
  absl::Status addTree(int root) {
    std::vector<std::pair<int, Eigen::Matrix4d>> stack{{root, Eigen::Matrix4d::Identity()}};
    while (!stack.empty()) {
      auto [index, parent] = stack.back();
      stack.pop_back();
      if (index < 0 || index >= static_cast<int>(model_.nodes.size())) {
        return invalid(absl::StrCat("the scene names node ", index, ", which does not exist"));
      }
      if (visited_.empty()) visited_.assign(model_.nodes.size(), 0);
      if (visited_[index])
        return invalid(absl::StrCat("node ", index, " is reached twice (the hierarchy is not a tree)"));
      visited_[index] = 1;
      const tinygltf::Node& node = model_.nodes[index];
      const Eigen::Matrix4d world = parent * localTransform(node);
      if (node.mesh >= 0) {
        if (node.mesh >= static_cast<int>(model_.meshes.size())) {
          return invalid(absl::StrCat("node ", index, " names mesh ", node.mesh, ", which does not exist"));
        }
        const tinygltf::Mesh& mesh = model_.meshes[node.mesh];
        for (size_t p = 0; p < mesh.primitives.size(); ++p) {
          const std::string what = absl::StrCat("mesh ", node.mesh, " primitive ", p);
          if (absl::Status s = addPrimitive(mesh.primitives[p], world, node.skin, what); !s.ok()) return s;
        }
      }
      for (auto c = node.children.rbegin(); c != node.children.rend(); ++c) stack.emplace_back(*c, world);
    }
    return absl::OkStatus();
  }

  absl::StatusOr<MeshSoup> finish() && {
    if (soup_.positions.empty()) return invalid("has no vertices in triangle primitives");
    if (soup_.triangles.empty()) return invalid("has no triangles");
    soup_.file_faces = static_cast<int64_t>(soup_.triangle_face.size());
    if (soup_.skin.joint_names.empty()) soup_.skin = {};  // nothing was skinned
    return std::move(soup_);
  }

 private:
  absl::Status addPrimitive(const tinygltf::Primitive& prim, const Eigen::Matrix4d& world, int skin,
                            const std::string& what) {
    if (prim.mode != TINYGLTF_MODE_TRIANGLES && prim.mode != TINYGLTF_MODE_TRIANGLE_STRIP &&
        prim.mode != TINYGLTF_MODE_TRIANGLE_FAN && prim.mode != -1) {
      return absl::OkStatus();  // points and lines have no surface
    }
    const int64_t first = static_cast<int64_t>(soup_.positions.size() / 3);
    absl::StatusOr<int64_t> nv = addPositions(prim, world, first, what);
    if (!nv.ok()) return nv.status();
    if (keep_skin_) {
      if (absl::Status s = addSkin(prim, skin, *nv, what); !s.ok()) return s;
    }
    absl::StatusOr<std::vector<int64_t>> corners = readCorners(prim, *nv, what);
    if (!corners.ok()) return corners.status();
    return addTriangles(prim.mode, *corners, first, world.topLeftCorner<3, 3>().determinant() < 0, what);
  }

  // The primitive's POSITION accessor, transformed by its node's world matrix, appended to the
  // soup's `first` vertices; returns the primitive's vertex count.
  absl::StatusOr<int64_t> addPositions(const tinygltf::Primitive& prim, const Eigen::Matrix4d& world, int64_t first,
                                       const std::string& what) {
    auto pos = prim.attributes.find("POSITION");
    if (pos == prim.attributes.end()) return invalid(absl::StrCat(what, " has no POSITION attribute"));
    AccessorReader positions(model_);
    if (absl::Status s = positions.check(pos->second, 3, absl::StrCat(what, " POSITION")); !s.ok()) return s;
    const tinygltf::Accessor& pa = model_.accessors[pos->second];
    if (pa.componentType != TINYGLTF_COMPONENT_TYPE_FLOAT) {
      return invalid(absl::StrCat(what, " POSITION is not float (component type ", pa.componentType, ")"));
    }
    const int64_t nv = static_cast<int64_t>(pa.count);
    if (first + nv > limits_.max_vertices) return exceeded();
    const Eigen::Matrix3d linear = world.topLeftCorner<3, 3>();
    const Eigen::Vector3d offset = world.topRightCorner<3, 1>();
    for (int64_t i = 0; i < nv; ++i) {
      float p[3];
      std::memcpy(p, positions.element(uint64_t(i)), sizeof p);
      const Eigen::Vector3d x = linear * Eigen::Vector3d(p[0], p[1], p[2]) + offset;
      if (!std::isfinite(x.x()) || !std::isfinite(x.y()) || !std::isfinite(x.z())) {
        return invalid(absl::StrCat(what, " vertex ", i, " has a non-finite coordinate"));
      }
      soup_.positions.insert(soup_.positions.end(), {x.x(), x.y(), x.z()});
      if ((i & 0xffff) == 0xffff && check_) {
        if (absl::Status s = check_(); !s.ok()) return s;
      }
    }
    return nv;
  }

  // Corner indices: the index accessor (each below the primitive's `nv` vertices), or 0..nv-1.
  absl::StatusOr<std::vector<int64_t>> readCorners(const tinygltf::Primitive& prim, int64_t nv,
                                                   const std::string& what) {
    std::vector<int64_t> corners;
    if (prim.indices < 0) {
      corners.resize(static_cast<size_t>(nv));
      for (int64_t i = 0; i < nv; ++i) corners[i] = i;
      return corners;
    }
    AccessorReader indices(model_);
    if (absl::Status s = indices.check(prim.indices, 1, absl::StrCat(what, " indices")); !s.ok()) return s;
    const tinygltf::Accessor& ia = model_.accessors[prim.indices];
    if (int64_t(ia.count) > 3 * (limits_.max_faces + 2)) return exceeded();
    corners.resize(ia.count);
    for (size_t k = 0; k < ia.count; ++k) {
      const unsigned char* e = indices.element(k);
      switch (ia.componentType) {
        case TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE:
          corners[k] = *e;
          break;
        case TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT: {
          uint16_t v;
          std::memcpy(&v, e, sizeof v);
          corners[k] = v;
          break;
        }
        case TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT: {
          uint32_t v;
          std::memcpy(&v, e, sizeof v);
          corners[k] = v;
          break;
        }
        default:
          return invalid(absl::StrCat(what, " indices have component type ", ia.componentType,
                                      " (unsigned byte, short or int expected)"));
      }
      if (corners[k] >= nv) {
        return invalid(
            absl::StrCat(what, " index ", k, " is ", corners[k], " but the primitive has ", nv, " vertices"));
      }
    }
    return corners;
  }

  // The triangles of a list, strip or fan of corners (vertex indices from `first`), reversed when
  // the node's matrix mirrors.
  absl::Status addTriangles(int mode, const std::vector<int64_t>& corners, int64_t first, bool mirrored,
                            const std::string& what) {
    auto add = [&](int64_t a, int64_t b, int64_t c) -> absl::Status {
      if (static_cast<int64_t>(soup_.triangle_face.size()) >= limits_.max_faces) return exceeded();
      if (mirrored) std::swap(b, c);
      soup_.triangles.insert(soup_.triangles.end(), {first + a, first + b, first + c});
      soup_.triangle_face.push_back(static_cast<int64_t>(soup_.triangle_face.size()));
      return absl::OkStatus();
    };
    const size_t n = corners.size();
    absl::Status s;
    if (mode == TINYGLTF_MODE_TRIANGLE_STRIP) {
      for (size_t k = 0; k + 2 < n && s.ok(); ++k) {
        s = k % 2 == 0 ? add(corners[k], corners[k + 1], corners[k + 2])
                       : add(corners[k + 1], corners[k], corners[k + 2]);
      }
    } else if (mode == TINYGLTF_MODE_TRIANGLE_FAN) {
      for (size_t k = 1; k + 1 < n && s.ok(); ++k) s = add(corners[0], corners[k], corners[k + 1]);
    } else {
      if (n % 3 != 0) return invalid(absl::StrCat(what, " has ", n, " corner indices, not a multiple of 3"));
      for (size_t k = 0; k + 2 < n && s.ok(); k += 3) s = add(corners[k], corners[k + 1], corners[k + 2]);
    }
    return s;
  }

  // The primitive's JOINTS_0 / WEIGHTS_0 (when its node has a skin) for its `nv` vertices, or
  // empty slots; joints become indices into the list of every skin's joint nodes.
  absl::Status addSkin(const tinygltf::Primitive& prim, int skin, int64_t nv, const std::string& what) {
    VertexSkin& out = soup_.skin;
    const size_t first = out.joints.size();
    out.joints.resize(first + 4 * size_t(nv), -1);
    out.weights.resize(first + 4 * size_t(nv), 0.0f);
    auto j = prim.attributes.find("JOINTS_0");
    auto w = prim.attributes.find("WEIGHTS_0");
    if (skin < 0 || j == prim.attributes.end() || w == prim.attributes.end()) return absl::OkStatus();
    if (skin >= static_cast<int>(model_.skins.size())) {
      return invalid(absl::StrCat(what, " names skin ", skin, ", which does not exist"));
    }
    const std::vector<int>& skin_joints = model_.skins[skin].joints;
    AccessorReader joints(model_), weights(model_);
    if (absl::Status s = joints.check(j->second, 4, what + " JOINTS_0"); !s.ok()) return s;
    if (absl::Status s = weights.check(w->second, 4, what + " WEIGHTS_0"); !s.ok()) return s;
    const tinygltf::Accessor& ja = model_.accessors[j->second];
    const tinygltf::Accessor& wa = model_.accessors[w->second];
    if (int64_t(ja.count) != nv || int64_t(wa.count) != nv) {
      return invalid(absl::StrCat(what, " has ", nv, " vertices but ", ja.count, " joints and ", wa.count, " weights"));
    }
    for (int64_t i = 0; i < nv; ++i) {
      float sum = 0;
      float ws[4];
      for (int k = 0; k < 4; ++k) {
        absl::StatusOr<double> jk = component(joints.element(uint64_t(i)), ja.componentType, k, false);
        absl::StatusOr<double> wk = component(weights.element(uint64_t(i)), wa.componentType, k, true);
        if (!jk.ok() || !wk.ok()) return invalid(absl::StrCat(what, " has joints or weights of an unsupported type"));
        const int64_t joint = int64_t(*jk);
        ws[k] = std::isfinite(*wk) && *wk > 0 ? float(*wk) : 0.0f;
        if (ws[k] == 0) continue;
        if (joint < 0 || joint >= int64_t(skin_joints.size()) || skin_joints[joint] < 0 ||
            skin_joints[joint] >= static_cast<int>(model_.nodes.size())) {
          return invalid(
              absl::StrCat(what, " vertex ", i, " names joint ", joint, " of a skin of ", skin_joints.size()));
        }
        out.joints[first + 4 * i + k] = jointIndex(skin_joints[joint]);
        sum += ws[k];
      }
      for (int k = 0; k < 4; ++k) out.weights[first + 4 * i + k] = sum > 0 ? ws[k] / sum : 0.0f;
    }
    return absl::OkStatus();
  }

  // Component k of an element: unsigned integers (normalised to [0, 1] for weights) or floats.
  static absl::StatusOr<double> component(const unsigned char* e, int type, int k, bool normalized) {
    switch (type) {
      case TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE:
        return normalized ? e[k] / 255.0 : double(e[k]);
      case TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT: {
        uint16_t v;
        std::memcpy(&v, e + 2 * k, 2);
        return normalized ? v / 65535.0 : double(v);
      }
      case TINYGLTF_COMPONENT_TYPE_FLOAT: {
        if (!normalized) break;
        float v;
        std::memcpy(&v, e + 4 * k, 4);
        return double(v);
      }
      default:
        break;
    }
    return absl::InvalidArgumentError("unsupported component type");
  }

  int32_t jointIndex(int node) {
    auto [it, inserted] = joint_index_.emplace(node, int32_t(soup_.skin.joint_names.size()));
    if (inserted) {
      const std::string& name = model_.nodes[node].name;
      soup_.skin.joint_names.push_back(name.empty() ? absl::StrCat("node ", node) : name.substr(0, 128));
    }
    return it->second;
  }

  absl::Status exceeded() const {
    return invalid(
        absl::StrCat("exceeds the limits of ", limits_.max_vertices, " vertices or ", limits_.max_faces, " faces"));
  }

  const tinygltf::Model& model_;
  MeshLimits limits_;
  const CheckPoint& check_;
  MeshSoup soup_;
  std::vector<char> visited_;  // nodes already walked
  bool keep_skin_ = false;
  std::map<int, int32_t> joint_index_;  // joint node -> index in soup_.skin.joint_names
};

}  // namespace

absl::StatusOr<MeshSoup> parseGltf(std::string_view bytes, bool binary, const MeshLimits& limits,
                                   const CheckPoint& check, bool keep_skin) {
  if (bytes.size() > std::numeric_limits<unsigned int>::max()) return invalid("is larger than glTF allows");
  tinygltf::TinyGLTF loader;
  loader.SetFsCallbacks(tinygltf::FsCallbacks{refuseFileExists, keepPath, refuseRead, refuseWrite, nullptr});
  loader.SetImageLoader(skipImage, nullptr);
  tinygltf::Model model;
  std::string err, warn;
  const auto length = static_cast<unsigned int>(bytes.size());
  const bool ok = binary ? loader.LoadBinaryFromMemory(&model, &err, &warn,
                                                       reinterpret_cast<const unsigned char*>(bytes.data()), length, "")
                         : loader.LoadASCIIFromString(&model, &err, &warn, bytes.data(), length, "");
  if (!ok) {
    while (!err.empty() && (err.back() == '\n' || err.back() == ' ')) err.pop_back();
    return invalid(absl::StrCat("is not valid glTF: ", quoteInput(err, 200)));
  }
  if (check) {
    if (absl::Status s = check(); !s.ok()) return s;
  }
  SoupWriter writer(model, limits, check, keep_skin);
  const int scene = model.defaultScene >= 0 ? model.defaultScene : 0;
  if (scene < static_cast<int>(model.scenes.size())) {
    for (int node : model.scenes[scene].nodes) {
      if (absl::Status s = writer.addTree(node); !s.ok()) return s;
    }
  } else if (model.scenes.empty()) {
    // No scene: every root node (one no other node names as a child).
    std::vector<char> child(model.nodes.size(), 0);
    for (const tinygltf::Node& n : model.nodes)
      for (int c : n.children)
        if (c >= 0 && c < static_cast<int>(child.size())) child[c] = 1;
    for (size_t n = 0; n < model.nodes.size(); ++n) {
      if (child[n]) continue;
      if (absl::Status s = writer.addTree(static_cast<int>(n)); !s.ok()) return s;
    }
  } else {
    return invalid(absl::StrCat("names scene ", scene, " as its default but has ", model.scenes.size(), " scenes"));
  }
  return std::move(writer).finish();
}

}  // namespace meshattn::geometry
