#include "train/iqm_loader.h"

#include <Eigen/SVD>
#include <cstring>
#include <fstream>
#include <sstream>

#include "absl/strings/str_cat.h"
#include "train/skinning_weights.h"
#include "worker/geometry/mesh_io.h"

namespace meshattn::train {

namespace {

struct Header {
  uint32_t version, filesize, flags, num_text, ofs_text, num_meshes, ofs_meshes, num_vertexarrays, num_vertexes,
      ofs_vertexarrays, num_triangles, ofs_triangles, ofs_adjacency, num_joints, ofs_joints, num_poses, ofs_poses,
      num_anims, ofs_anims, num_frames, num_framechannels, ofs_frames, ofs_bounds, num_comment, ofs_comment,
      num_extensions, ofs_extensions;
};
static_assert(sizeof(Header) == 27 * 4);

enum VertexArrayType : uint32_t { kPosition = 0, kBlendIndexes = 4, kBlendWeights = 5 };
enum Format : uint32_t { kUbyte = 1, kFloat = 7 };

Eigen::Matrix4d trs(const float* t, const float* q, const float* s) {
  Eigen::Quaterniond r(q[3], q[0], q[1], q[2]);  // IQM stores x y z w
  r.normalize();
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = r.toRotationMatrix() * Eigen::Vector3d(s[0], s[1], s[2]).asDiagonal();
  m.block<3, 1>(0, 3) = Eigen::Vector3d(t[0], t[1], t[2]);
  return m;
}

Eigen::Matrix3d nearestRotation(const Eigen::Matrix3d& m) {
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(m, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d d = Eigen::Matrix3d::Identity();
  d(2, 2) = (svd.matrixU() * svd.matrixV().transpose()).determinant() < 0 ? -1 : 1;
  return svd.matrixU() * d * svd.matrixV().transpose();
}

// Recorded global joint transforms of every frame (original hierarchy).
std::vector<std::vector<Eigen::Matrix4d>> recordedGlobals(const SkinnedCharacter& c, const IqmAnimation& a) {
  std::vector<std::vector<Eigen::Matrix4d>> G(a.local.size(), std::vector<Eigen::Matrix4d>(c.joints.size()));
  for (size_t f = 0; f < a.local.size(); ++f) {
    for (size_t j = 0; j < c.joints.size(); ++j) {
      const int p = c.joints[j].parent;
      G[f][j] = (p < 0 ? Eigen::Matrix4d::Identity() : G[f][size_t(p)]) * a.local[f][j];
    }
  }
  return G;
}

// IK-driven joints: a weighted joint below a helper whose local translation moves in the
// recording (mrfixit's hands hang off ArmIK targets) cannot be driven by a rotation-only pose.
// Such a joint is re-attached to the nearest joint (by bind-pose origin) outside every translating
// subtree (the forearm's end), joints are reordered parents first, and the recorded local
// transforms are re-expressed in the new hierarchy (the recorded globals are unchanged).
// Joints whose local translation moves in a recording, beyond `tolerance` of the bind pose.
std::vector<char> translatingJoints(const IqmCharacter& m, double tolerance) {
  const SkinnedCharacter& c = m.character;
  const int n = c.numJoints();
  std::vector<char> translating(size_t(n), 0);
  for (const IqmAnimation& a : m.animations) {
    for (const auto& frame : a.local) {
      for (int j = 0; j < n; ++j) {
        const Joint& joint = c.joints[size_t(j)];
        if (joint.parent < 0) continue;
        const Eigen::Matrix4d bind_local = c.joints[size_t(joint.parent)].bind_global.inverse() * joint.bind_global;
        if ((bind_local.inverse() * frame[size_t(j)]).block<3, 1>(0, 3).norm() > tolerance) translating[size_t(j)] = 1;
      }
    }
  }
  return translating;
}

// The new parents: a weighted, non-translating joint moved by a translating ancestor goes to the
// nearest joint outside every translating subtree. Empty when nothing changes.
std::vector<int> reattachedParents(const SkinnedCharacter& c, const std::vector<char>& translating) {
  const int n = c.numJoints();
  std::vector<char> below(size_t(n), 0);  // in a translating subtree, before any change
  for (int j = 0; j < n; ++j) {
    const int p = c.joints[size_t(j)].parent;
    below[size_t(j)] = translating[size_t(j)] || (p >= 0 && below[size_t(p)]);
  }
  std::vector<double> weight(size_t(n), 0.0);
  for (int k = 0; k < c.weights.outerSize(); ++k) {
    for (Eigen::SparseMatrix<double, Eigen::RowMajor>::InnerIterator it(c.weights, k); it; ++it)
      weight[size_t(it.col())] += it.value();
  }
  std::vector<int> parent(static_cast<size_t>(n));
  for (int j = 0; j < n; ++j) parent[size_t(j)] = c.joints[size_t(j)].parent;
  std::vector<char> moved_now(size_t(n), 0);
  bool changed = false;
  for (int j = 0; j < n; ++j) {
    const int p = parent[size_t(j)];
    moved_now[size_t(j)] = translating[size_t(j)] || (p >= 0 && moved_now[size_t(p)]);
    if (!moved_now[size_t(j)] || translating[size_t(j)] || weight[size_t(j)] <= 0) continue;
    int best = -1;
    double best_d = 0;
    for (int k = 0; k < n; ++k) {
      if (below[size_t(k)]) continue;
      const double d =
          (c.joints[size_t(k)].bind_global.block<3, 1>(0, 3) - c.joints[size_t(j)].bind_global.block<3, 1>(0, 3))
              .norm();
      if (best < 0 || d < best_d) best = k, best_d = d;
    }
    if (best < 0) continue;
    parent[size_t(j)] = best;
    moved_now[size_t(j)] = 0;
    changed = true;
  }
  return changed ? parent : std::vector<int>{};
}

// Applies new parents: joints reordered parents first, weights re-indexed, the recorded local
// transforms re-expressed in the new hierarchy (the recorded globals are unchanged).
void reparent(IqmCharacter& m, const std::vector<int>& parent) {
  SkinnedCharacter& c = m.character;
  const int n = c.numJoints();
  std::vector<int> depth(static_cast<size_t>(n), 0), order(static_cast<size_t>(n));
  for (int j = 0; j < n; ++j)
    for (int p = parent[size_t(j)]; p >= 0; p = parent[size_t(p)]) ++depth[size_t(j)];
  for (int j = 0; j < n; ++j) order[size_t(j)] = j;
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return depth[size_t(a)] < depth[size_t(b)]; });
  std::vector<int> position(static_cast<size_t>(n));
  for (int k = 0; k < n; ++k) position[size_t(order[size_t(k)])] = k;
  std::vector<std::vector<std::vector<Eigen::Matrix4d>>> globals;
  for (const IqmAnimation& a : m.animations) globals.push_back(recordedGlobals(c, a));
  std::vector<Joint> joints(static_cast<size_t>(n));
  for (int k = 0; k < n; ++k) {
    joints[size_t(k)] = c.joints[size_t(order[size_t(k)])];
    const int p = parent[size_t(order[size_t(k)])];
    joints[size_t(k)].parent = p < 0 ? -1 : position[size_t(p)];
  }
  std::vector<Eigen::Triplet<double>> t;
  for (int r = 0; r < c.weights.outerSize(); ++r) {
    for (Eigen::SparseMatrix<double, Eigen::RowMajor>::InnerIterator it(c.weights, r); it; ++it) {
      t.emplace_back(r, position[size_t(it.col())], it.value());
    }
  }
  c.weights.setZero();
  c.weights.setFromTriplets(t.begin(), t.end());
  c.joints = joints;
  for (size_t a = 0; a < m.animations.size(); ++a) {
    for (size_t f = 0; f < m.animations[a].local.size(); ++f) {
      std::vector<Eigen::Matrix4d> local(static_cast<size_t>(n));
      for (int k = 0; k < n; ++k) {
        const Eigen::Matrix4d& g = globals[a][f][size_t(order[size_t(k)])];
        const int p = joints[size_t(k)].parent;
        local[size_t(k)] = p < 0 ? g : globals[a][f][size_t(order[size_t(p)])].inverse() * g;
      }
      m.animations[a].local[f] = std::move(local);
    }
  }
}

void reattachIkJoints(IqmCharacter& m) {
  const double tolerance = 1e-3 * geometry::boundingBox(m.character.rest.V).diagonal();
  const std::vector<int> parent = reattachedParents(m.character, translatingJoints(m, tolerance));
  if (!parent.empty()) reparent(m, parent);
}

// An IQM file's bytes and header, with the checks every section read makes.
struct IqmFile {
  std::string_view bytes;
  std::string name;
  Header h;
  absl::Status bad(const std::string& why) const { return absl::InvalidArgumentError(absl::StrCat(name, ": ", why)); }
  bool inside(uint64_t offset, uint64_t size) const { return offset + size <= bytes.size(); }
  std::string text(uint32_t at) const {
    if (at >= h.num_text) return "";
    return std::string(bytes.data() + h.ofs_text + at, strnlen(bytes.data() + h.ofs_text + at, h.num_text - at));
  }
};

absl::Status readIqmJoints(const IqmFile& file, SkinnedCharacter& c) {
  const Header& h = file.h;
  for (uint32_t j = 0; j < h.num_joints; ++j) {
    const char* p = file.bytes.data() + h.ofs_joints + 48 * j;
    uint32_t name_at;
    int32_t parent;
    float f[10];
    std::memcpy(&name_at, p, 4);
    std::memcpy(&parent, p + 4, 4);
    std::memcpy(f, p + 8, 40);
    if (parent >= int32_t(j)) return file.bad(absl::StrCat("joint ", j, " comes before its parent ", parent));
    const Eigen::Matrix4d base_local = trs(f, f + 3, f + 7);
    Joint joint;
    joint.name = file.text(name_at);
    joint.parent = parent;
    joint.bind_global = parent < 0 ? base_local : c.joints[size_t(parent)].bind_global * base_local;
    c.joints.push_back(joint);
  }
  return absl::OkStatus();
}

// The vertex arrays the loader reads: positions (float3), blend indexes and weights (ubyte4).
struct IqmArrays {
  const char* pos = nullptr;
  const char* bidx = nullptr;
  const char* bwgt = nullptr;
};

absl::StatusOr<IqmArrays> findIqmArrays(const IqmFile& file) {
  const Header& h = file.h;
  IqmArrays a;
  for (uint32_t k = 0; k < h.num_vertexarrays; ++k) {
    uint32_t va[5];
    std::memcpy(va, file.bytes.data() + h.ofs_vertexarrays + 20 * k, 20);
    const uint32_t type = va[0], format = va[2], size = va[3], offset = va[4];
    const uint64_t bytes_per = format == kFloat ? 4 : 1;
    if (!file.inside(offset, uint64_t(h.num_vertexes) * size * bytes_per))
      return file.bad("a vertex array reaches beyond the file");
    if (type == kPosition && format == kFloat && size == 3) a.pos = file.bytes.data() + offset;
    if (type == kBlendIndexes && format == kUbyte && size == 4) a.bidx = file.bytes.data() + offset;
    if (type == kBlendWeights && format == kUbyte && size == 4) a.bwgt = file.bytes.data() + offset;
  }
  if (!a.pos || !a.bidx || !a.bwgt) {
    return file.bad("positions (float3), blend indexes and blend weights (ubyte4) are required");
  }
  return a;
}

// The rest mesh (welded, outward) and the skinning weights.
absl::Status readIqmMesh(const IqmFile& file, const IqmArrays& arrays, SkinnedCharacter& c) {
  const Header& h = file.h;
  const char* pos = arrays.pos;
  const char* bidx = arrays.bidx;
  const char* bwgt = arrays.bwgt;
  geometry::SurfaceMesh soup;
  soup.V.resize(h.num_vertexes, 3);
  std::vector<std::vector<std::pair<int, double>>> raw(h.num_vertexes);
  for (uint32_t i = 0; i < h.num_vertexes; ++i) {
    float v[3];
    std::memcpy(v, pos + 12 * i, 12);
    soup.V.row(i) << v[0], v[1], v[2];
    for (int k = 0; k < 4; ++k) {
      const uint8_t q = uint8_t(bidx[4 * i + k]), w = uint8_t(bwgt[4 * i + k]);
      if (w == 0) continue;
      if (q >= h.num_joints)
        return file.bad(absl::StrCat("vertex ", i, " has weight on joint ", int(q), " of ", h.num_joints));
      raw[i].push_back({int(q), w / 255.0});
    }
  }
  soup.F.resize(h.num_triangles, 3);
  for (uint32_t t = 0; t < h.num_triangles; ++t) {
    uint32_t idx[3];
    std::memcpy(idx, file.bytes.data() + h.ofs_triangles + 12 * t, 12);
    for (int k = 0; k < 3; ++k) {
      if (idx[k] >= h.num_vertexes) return file.bad(absl::StrCat("triangle ", t, " references vertex ", idx[k]));
      soup.F(t, k) = int32_t(idx[k]);
    }
  }
  // Outward orientation: the signed volume of a (nearly) closed surface is positive.
  double volume = 0;
  for (Eigen::Index t = 0; t < soup.F.rows(); ++t) {
    volume += soup.V.row(soup.F(t, 0)).dot(soup.V.row(soup.F(t, 1)).cross(soup.V.row(soup.F(t, 2))));
  }
  if (volume < 0) soup.F.col(1).swap(soup.F.col(2));
  setWeldedRest(c, soup, raw);
  return validateCharacter(c);
}

// Every frame's local transform per pose (joint): the channels its mask marks as animated.
absl::StatusOr<std::vector<std::vector<Eigen::Matrix4d>>> readIqmFrames(const IqmFile& file) {
  const Header& h = file.h;
  std::vector<std::vector<Eigen::Matrix4d>> frames(h.num_frames, std::vector<Eigen::Matrix4d>(h.num_poses));
  const char* channels = file.bytes.data() + h.ofs_frames;
  uint64_t read = 0;
  for (uint32_t f = 0; f < h.num_frames; ++f) {
    for (uint32_t j = 0; j < h.num_poses; ++j) {
      const char* p = file.bytes.data() + h.ofs_poses + 88 * j;
      uint32_t mask;
      float offset[10], scale[10], value[10];
      std::memcpy(&mask, p + 4, 4);
      std::memcpy(offset, p + 8, 40);
      std::memcpy(scale, p + 48, 40);
      for (int k = 0; k < 10; ++k) {
        value[k] = offset[k];
        if (mask & (1u << k)) {
          if (read >= uint64_t(h.num_frames) * h.num_framechannels) return file.bad("frame channels overrun");
          uint16_t q;
          std::memcpy(&q, channels + 2 * read++, 2);
          value[k] += float(q) * scale[k];
        }
      }
      frames[f][j] = trs(value, value + 3, value + 7);
    }
  }
  return frames;
}

absl::Status readIqmAnimations(const IqmFile& file, IqmCharacter& out) {
  const Header& h = file.h;
  if (h.num_poses != h.num_joints) return file.bad("animation poses do not match the joints");
  if (!file.inside(h.ofs_poses, uint64_t(h.num_poses) * 88) || !file.inside(h.ofs_anims, uint64_t(h.num_anims) * 20) ||
      !file.inside(h.ofs_frames, uint64_t(h.num_frames) * h.num_framechannels * 2)) {
    return file.bad("the animation sections reach beyond the end of the file");
  }
  absl::StatusOr<std::vector<std::vector<Eigen::Matrix4d>>> frames = readIqmFrames(file);
  if (!frames.ok()) return frames.status();
  for (uint32_t a = 0; a < h.num_anims; ++a) {
    uint32_t rec[5];
    std::memcpy(rec, file.bytes.data() + h.ofs_anims + 20 * a, 20);
    float rate;
    std::memcpy(&rate, &rec[3], 4);
    if (uint64_t(rec[1]) + rec[2] > h.num_frames)
      return file.bad(absl::StrCat("animation ", a, " runs past the last frame"));
    IqmAnimation anim;
    anim.name = file.text(rec[0]);
    anim.framerate = rate;
    anim.local.assign(frames->begin() + rec[1], frames->begin() + rec[1] + rec[2]);
    out.animations.push_back(std::move(anim));
  }
  reattachIkJoints(out);
  return validateCharacter(out.character);
}

}  // namespace

absl::StatusOr<IqmCharacter> iqmCharacterFromBytes(std::string_view bytes, const std::string& name) {
  IqmFile file{bytes, name, {}};
  if (bytes.size() < 16 + sizeof(Header) || std::memcmp(bytes.data(), "INTERQUAKEMODEL\0", 16) != 0) {
    return file.bad("not an IQM file (magic INTERQUAKEMODEL missing)");
  }
  std::memcpy(&file.h, bytes.data() + 16, sizeof file.h);
  const Header& h = file.h;
  if (h.version != 2) return file.bad(absl::StrCat("IQM version ", h.version, ", only 2 is supported"));
  if (h.num_joints == 0) return file.bad("the model has no joints");
  if (!file.inside(h.ofs_joints, uint64_t(h.num_joints) * 48) ||
      !file.inside(h.ofs_triangles, uint64_t(h.num_triangles) * 12) ||
      !file.inside(h.ofs_vertexarrays, uint64_t(h.num_vertexarrays) * 20) || !file.inside(h.ofs_text, h.num_text)) {
    return file.bad("a section reaches beyond the end of the file");
  }
  absl::StatusOr<IqmArrays> arrays = findIqmArrays(file);
  if (!arrays.ok()) return arrays.status();
  IqmCharacter out;
  out.character.name = name;
  if (absl::Status s = readIqmJoints(file, out.character); !s.ok()) return s;
  if (absl::Status s = readIqmMesh(file, *arrays, out.character); !s.ok()) return s;
  if (h.num_anims > 0) {
    if (absl::Status s = readIqmAnimations(file, out); !s.ok()) return s;
  }
  return out;
}

absl::StatusOr<IqmCharacter> loadIqmCharacter(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat("cannot read ", path));
  std::stringstream s;
  s << in.rdbuf();
  return iqmCharacterFromBytes(s.str(), path);
}

Pose framePose(const SkinnedCharacter& c, const IqmAnimation& animation, int frame) {
  Pose pose = Pose::Zero(c.numJoints(), 3);
  for (int j = 0; j < c.numJoints(); ++j) {
    const Joint& joint = c.joints[size_t(j)];
    const Eigen::Matrix4d bind_local =
        joint.parent < 0 ? joint.bind_global : c.joints[size_t(joint.parent)].bind_global.inverse() * joint.bind_global;
    const Eigen::Matrix3d r =
        nearestRotation((bind_local.inverse() * animation.local[size_t(frame)][size_t(j)]).topLeftCorner<3, 3>());
    const Eigen::AngleAxisd aa(r);
    pose.row(j) = (aa.angle() * aa.axis()).transpose();
  }
  return pose;
}

geometry::Vertices frameVertices(const SkinnedCharacter& c, const IqmAnimation& animation, int frame) {
  std::vector<Eigen::Matrix4d> G(c.joints.size());
  for (int j = 0; j < c.numJoints(); ++j) {
    const int p = c.joints[size_t(j)].parent;
    G[size_t(j)] = (p < 0 ? Eigen::Matrix4d::Identity() : G[size_t(p)]) * animation.local[size_t(frame)][size_t(j)];
  }
  geometry::Vertices V(c.rest.numVertices(), 3);
  for (int64_t i = 0; i < c.rest.numVertices(); ++i) {
    Eigen::Matrix4d blend = Eigen::Matrix4d::Zero();
    for (Eigen::SparseMatrix<double, Eigen::RowMajor>::InnerIterator it(c.weights, i); it; ++it) {
      blend += it.value() * G[size_t(it.col())] * c.joints[size_t(it.col())].bind_global.inverse();
    }
    V.row(i) = (blend * Eigen::Vector4d(c.rest.V(i, 0), c.rest.V(i, 1), c.rest.V(i, 2), 1.0)).head<3>().transpose();
  }
  return V;
}

}  // namespace meshattn::train
