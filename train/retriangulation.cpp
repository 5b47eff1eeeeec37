#include "train/retriangulation.h"

#include <Eigen/Eigenvalues>
#include <OpenMesh/Core/Mesh/TriMesh_ArrayKernelT.hh>
#include <OpenMesh/Tools/Decimater/DecimaterT.hh>
#include <OpenMesh/Tools/Decimater/ModQuadricT.hh>
#include <algorithm>
#include <array>
#include <map>
#include <optional>
#include <random>
#include <stdexcept>

#include "absl/strings/str_cat.h"
#include "worker/geometry/connected_components.h"
#include "worker/geometry/mesh_io.h"

namespace meshattn::train {

namespace {

using geometry::SurfaceMesh;

// `p` written on source face f, if it lies on that face's closure.
std::optional<Eigen::Vector3d> expressOn(const SurfaceMesh& s, const SurfacePoint& p, int32_t f) {
  if (p.face == f) return p.barycentric;
  Eigen::Vector3d out = Eigen::Vector3d::Zero();
  for (int c = 0; c < 3; ++c) {
    if (p.barycentric[c] <= 0) continue;
    const int32_t v = s.F(p.face, c);
    int k = 0;
    while (k < 3 && s.F(f, k) != v) ++k;
    if (k == 3) return std::nullopt;
    out[k] += p.barycentric[c];
  }
  return out;
}

// The convex combination sum_k w_k p_k as a source surface point, if all p_k lie on one face.
std::optional<SurfacePoint> combine(const SurfaceMesh& s, const std::vector<std::vector<int32_t>>& vf,
                                    const std::vector<const SurfacePoint*>& points, const std::vector<double>& w) {
  std::vector<int32_t> candidates{points[0]->face};
  for (int c = 0; c < 3; ++c) {
    if (points[0]->barycentric[c] > 0) {
      const auto& around = vf[size_t(s.F(points[0]->face, c))];
      candidates.insert(candidates.end(), around.begin(), around.end());
    }
  }
  for (int32_t f : candidates) {
    SurfacePoint out;
    out.face = f;
    bool ok = true;
    for (size_t k = 0; k < points.size() && ok; ++k) {
      std::optional<Eigen::Vector3d> b = expressOn(s, *points[k], f);
      if (!b)
        ok = false;
      else
        out.barycentric += w[k] * *b;
    }
    if (ok) return out;
  }
  return std::nullopt;
}

using OmMesh = OpenMesh::TriMesh_ArrayKernelT<>;

SurfaceMesh assemble(const std::vector<Eigen::RowVector3d>& V, const std::vector<std::array<int32_t, 3>>& F) {
  SurfaceMesh m;
  m.V.resize(Eigen::Index(V.size()), 3);
  for (size_t i = 0; i < V.size(); ++i) m.V.row(Eigen::Index(i)) = V[i];
  m.F.resize(Eigen::Index(F.size()), 3);
  for (size_t f = 0; f < F.size(); ++f)
    for (int c = 0; c < 3; ++c) m.F(Eigen::Index(f), c) = F[f][size_t(c)];
  return m;
}

// Clears `keep` (#F) outside the group holding the most kept faces; `group(f)` names a face's
// group (a component root). Ties go to the smallest group name.
template <typename Group>
void keepLargestGroup(std::vector<char>* keep, Group&& group) {
  std::map<int64_t, int64_t> sizes;
  for (int32_t f = 0; f < int32_t(keep->size()); ++f)
    if ((*keep)[size_t(f)]) ++sizes[group(f)];
  int64_t best = 0, best_size = 0;
  for (const auto& [root, n] : sizes)
    if (n > best_size) best = root, best_size = n;
  for (int32_t f = 0; f < int32_t(keep->size()); ++f) (*keep)[size_t(f)] = (*keep)[size_t(f)] && group(f) == best;
}

// The faces of `s` flagged in `keep` (#F), unreferenced vertices dropped; each kept vertex keeps
// its place, so its point is the source vertex itself.
Retriangulation keptFaces(const SurfaceMesh& s, const std::vector<char>& keep) {
  SurfaceMesh piece;
  piece.V = s.V;
  std::vector<int32_t> kept;
  for (int32_t f = 0; f < s.numFaces(); ++f)
    if (keep[size_t(f)]) kept.push_back(f);
  piece.F.resize(Eigen::Index(kept.size()), 3);
  for (size_t i = 0; i < kept.size(); ++i) piece.F.row(Eigen::Index(i)) = s.F.row(kept[i]);
  const geometry::LoadedMesh clean = geometry::cleanMesh(piece, {});
  const Retriangulation all = identity(s);
  Retriangulation out;
  out.mesh = clean.mesh;
  for (int64_t src : clean.source_vertex) out.source.push_back(all.source[size_t(src)]);
  return out;
}

}  // namespace

std::vector<std::vector<int32_t>> vertexFaces(const SurfaceMesh& m) {
  std::vector<std::vector<int32_t>> vf(size_t(m.numVertices()));
  for (int32_t f = 0; f < m.numFaces(); ++f)
    for (int c = 0; c < 3; ++c) vf[size_t(m.F(f, c))].push_back(f);
  return vf;
}

int32_t nearestSourceVertex(const SurfaceMesh& s, const SurfacePoint& p) {
  Eigen::Index corner = 0;
  p.barycentric.maxCoeff(&corner);
  return s.F(p.face, corner);
}

Eigen::RowVector3d evaluate(const SurfaceMesh& s, const SurfacePoint& p) {
  Eigen::RowVector3d x = Eigen::RowVector3d::Zero();
  for (int c = 0; c < 3; ++c) x += p.barycentric[c] * s.V.row(s.F(p.face, c));
  return x;
}

Eigen::MatrixXd transfer(const SurfaceMesh& s, const Retriangulation& r, const Eigen::MatrixXd& values) {
  Eigen::MatrixXd out(r.mesh.numVertices(), values.cols());
  for (size_t i = 0; i < r.source.size(); ++i) {
    const SurfacePoint& p = r.source[i];
    out.row(Eigen::Index(i)).setZero();
    for (int c = 0; c < 3; ++c) out.row(Eigen::Index(i)) += p.barycentric[c] * values.row(s.F(p.face, c));
  }
  return out;
}

Retriangulation identity(const SurfaceMesh& s) {
  Retriangulation r;
  r.mesh = s;
  r.source.resize(size_t(s.numVertices()));
  for (int32_t f = 0; f < s.numFaces(); ++f) {
    for (int c = 0; c < 3; ++c) {
      SurfacePoint& p = r.source[size_t(s.F(f, c))];
      if (p.face >= 0) continue;
      p.face = f;
      p.barycentric = Eigen::Vector3d::Unit(c);
    }
  }
  return r;
}

Retriangulation subdivide(const SurfaceMesh& s, const Retriangulation& cur) {
  const auto vf = vertexFaces(s);
  Retriangulation out;
  out.source = cur.source;
  std::vector<Eigen::RowVector3d> V;
  for (int64_t i = 0; i < cur.mesh.numVertices(); ++i) V.push_back(cur.mesh.V.row(i));
  std::map<std::pair<int32_t, int32_t>, int32_t> midpoint;
  auto mid = [&](int32_t a, int32_t b) -> int32_t {
    const auto key = std::minmax(a, b);
    auto it = midpoint.find(key);
    if (it != midpoint.end()) return it->second;
    std::optional<SurfacePoint> p = combine(s, vf, {&cur.source[size_t(a)], &cur.source[size_t(b)]}, {0.5, 0.5});
    const int32_t id = int32_t(V.size());
    // Off the source (an edge of a coarsened face): the source point of the nearer end point
    // would not be exact, so such edges are never subdivided by the callers (see splitFaces).
    out.source.push_back(p ? *p : cur.source[size_t(a)]);
    V.push_back(p ? evaluate(s, *p) : Eigen::RowVector3d(0.5 * (V[size_t(a)] + V[size_t(b)])));
    midpoint.emplace(key, id);
    return id;
  };
  std::vector<std::array<int32_t, 3>> F;
  for (int64_t f = 0; f < cur.mesh.numFaces(); ++f) {
    const int32_t a = cur.mesh.F(f, 0), b = cur.mesh.F(f, 1), c = cur.mesh.F(f, 2);
    const int32_t ab = mid(a, b), bc = mid(b, c), ca = mid(c, a);
    F.push_back({a, ab, ca});
    F.push_back({ab, b, bc});
    F.push_back({ca, bc, c});
    F.push_back({ab, bc, ca});
  }
  out.mesh = assemble(V, F);
  return out;
}

Retriangulation splitFaces(const SurfaceMesh& s, const Retriangulation& cur, const std::vector<char>& split) {
  const auto vf = vertexFaces(s);
  Retriangulation out;
  out.source = cur.source;
  std::vector<Eigen::RowVector3d> V;
  for (int64_t i = 0; i < cur.mesh.numVertices(); ++i) V.push_back(cur.mesh.V.row(i));
  std::vector<std::array<int32_t, 3>> F;
  for (int64_t f = 0; f < cur.mesh.numFaces(); ++f) {
    const int32_t a = cur.mesh.F(f, 0), b = cur.mesh.F(f, 1), c = cur.mesh.F(f, 2);
    std::optional<SurfacePoint> p;
    if (split[size_t(f)]) {
      p = combine(s, vf, {&cur.source[size_t(a)], &cur.source[size_t(b)], &cur.source[size_t(c)]},
                  {1.0 / 3, 1.0 / 3, 1.0 / 3});
    }
    if (!p) {  // not asked, or the face is not on the source surface (a coarsened face)
      F.push_back({a, b, c});
      continue;
    }
    const int32_t m = int32_t(V.size());
    V.push_back(evaluate(s, *p));
    out.source.push_back(*p);
    F.push_back({a, b, m});
    F.push_back({b, c, m});
    F.push_back({c, a, m});
  }
  out.mesh = assemble(V, F);
  return out;
}

absl::StatusOr<Retriangulation> coarsen(const SurfaceMesh& s, const Retriangulation& cur, double keep_fraction,
                                        const std::vector<char>& locked) {
  (void)s;
  OmMesh om;
  OpenMesh::VPropHandleT<int> original;
  om.add_property(original);
  std::vector<OmMesh::VertexHandle> vh;
  for (int64_t i = 0; i < cur.mesh.numVertices(); ++i) {
    vh.push_back(om.add_vertex(OmMesh::Point(cur.mesh.V(i, 0), cur.mesh.V(i, 1), cur.mesh.V(i, 2))));
    om.property(original, vh.back()) = int(i);
  }
  for (int64_t f = 0; f < cur.mesh.numFaces(); ++f) {
    if (!om.add_face(vh[size_t(cur.mesh.F(f, 0))], vh[size_t(cur.mesh.F(f, 1))], vh[size_t(cur.mesh.F(f, 2))])
             .is_valid()) {
      return absl::InvalidArgumentError(absl::StrCat("coarsen: face ", f, " makes the mesh non-manifold"));
    }
  }
  om.request_vertex_status();
  om.request_edge_status();
  om.request_face_status();
  om.request_face_normals();
  om.update_face_normals();
  for (size_t i = 0; i < locked.size() && i < vh.size(); ++i) {
    if (locked[i]) om.status(vh[i]).set_locked(true);
  }
  OpenMesh::Decimater::DecimaterT<OmMesh> decimater(om);
  OpenMesh::Decimater::ModQuadricT<OmMesh>::Handle quadric;
  decimater.add(quadric);
  decimater.initialize();
  decimater.decimate_to(size_t(std::max<double>(4, keep_fraction * double(om.n_vertices()))));
  om.garbage_collection();
  Retriangulation out;
  out.mesh.V.resize(Eigen::Index(om.n_vertices()), 3);
  out.source.resize(om.n_vertices());
  for (const auto& v : om.vertices()) {
    const int o = om.property(original, v);
    out.mesh.V.row(v.idx()) = cur.mesh.V.row(o);
    out.source[size_t(v.idx())] = cur.source[size_t(o)];
  }
  out.mesh.F.resize(Eigen::Index(om.n_faces()), 3);
  for (const auto& f : om.faces()) {
    int c = 0;
    for (const auto& v : om.fv_range(f)) out.mesh.F(f.idx(), c++) = v.idx();
  }
  return out;
}

absl::StatusOr<Retriangulation> coarsened(const SurfaceMesh& s, double keep_fraction) {
  return coarsen(s, identity(s), keep_fraction);
}

Retriangulation subdivided(const SurfaceMesh& s) { return subdivide(s, identity(s)); }

absl::StatusOr<Retriangulation> variableDensity(const SurfaceMesh& s) {
  // Split along the first principal axis at the median.
  const Eigen::RowVector3d centre = s.V.colwise().mean();
  const Eigen::MatrixXd X = s.V.rowwise() - centre;
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> pca(X.transpose() * X);
  const Eigen::VectorXd t = X * pca.eigenvectors().col(2);
  std::vector<double> sorted(t.data(), t.data() + t.size());
  std::nth_element(sorted.begin(), sorted.begin() + sorted.size() / 2, sorted.end());
  const double median = sorted[sorted.size() / 2];
  std::vector<char> fine(size_t(s.numVertices()));
  for (int64_t i = 0; i < s.numVertices(); ++i) fine[size_t(i)] = t[i] > median;
  absl::StatusOr<Retriangulation> half = coarsen(s, identity(s), 0.75, fine);  // the coarse half loses about half
  if (!half.ok()) return half.status();
  std::vector<char> split(size_t(half->mesh.numFaces()), 0);
  for (int64_t f = 0; f < half->mesh.numFaces(); ++f) {
    bool all_fine = true;
    for (int c = 0; c < 3; ++c) {
      const SurfacePoint& p = half->source[size_t(half->mesh.F(f, c))];
      all_fine &= bool(fine[size_t(nearestSourceVertex(s, p))]);
    }
    split[size_t(f)] = all_fine;
  }
  return splitFaces(s, *half, split);
}

Retriangulation randomRemesh(const SurfaceMesh& s, uint64_t seed, double flip_fraction, double split_fraction) {
  std::mt19937_64 rng(seed);
  Retriangulation r = identity(s);
  // Edge -> the (up to two) faces using it, rebuilt as flips go.
  auto edgeFaces = [&](const SurfaceMesh& m) {
    std::map<std::pair<int32_t, int32_t>, std::vector<int32_t>> e;
    for (int32_t f = 0; f < m.numFaces(); ++f)
      for (int c = 0; c < 3; ++c) e[std::minmax(m.F(f, c), m.F(f, (c + 1) % 3))].push_back(f);
    return e;
  };
  auto edges = edgeFaces(r.mesh);
  std::vector<std::pair<int32_t, int32_t>> keys;
  for (const auto& [k, faces] : edges)
    if (faces.size() == 2) keys.push_back(k);
  std::shuffle(keys.begin(), keys.end(), rng);
  const size_t flips = size_t(flip_fraction * double(keys.size()));
  SurfaceMesh& m = r.mesh;
  std::vector<char> touched(size_t(m.numFaces()), 0);
  auto normal = [&](int32_t a, int32_t b, int32_t c) {
    return Eigen::Vector3d((m.V.row(b) - m.V.row(a)).cross(m.V.row(c) - m.V.row(a)));
  };
  size_t done = 0;
  for (const auto& [a0, b0] : keys) {
    if (done >= flips) break;
    auto it = edges.find({a0, b0});
    if (it == edges.end() || it->second.size() != 2) continue;
    const int32_t f0 = it->second[0], f1 = it->second[1];
    if (touched[size_t(f0)] || touched[size_t(f1)]) continue;  // one flip per face keeps the bookkeeping simple
    // Orient: f0 = (a, b, c), f1 contains (b, a, d).
    int k = 0;
    while (!((m.F(f0, k) == a0 && m.F(f0, (k + 1) % 3) == b0) || (m.F(f0, k) == b0 && m.F(f0, (k + 1) % 3) == a0))) ++k;
    const int32_t a = m.F(f0, k), b = m.F(f0, (k + 1) % 3), c = m.F(f0, (k + 2) % 3);
    int32_t d = -1;
    for (int q = 0; q < 3; ++q)
      if (m.F(f1, q) != a && m.F(f1, q) != b) d = m.F(f1, q);
    if (d < 0 || c == d || edges.count(std::minmax(c, d))) continue;
    const Eigen::Vector3d n0 = normal(a, b, c) + normal(b, a, d);
    const Eigen::Vector3d n1 = normal(c, a, d), n2 = normal(d, b, c);
    if (n1.dot(n0) <= 0 || n2.dot(n0) <= 0 || n1.norm() < 1e-12 || n2.norm() < 1e-12) continue;  // no fold-over
    m.F.row(f0) << c, a, d;
    m.F.row(f1) << d, b, c;
    touched[size_t(f0)] = touched[size_t(f1)] = 1;
    // Local update of the edge map: (a, b) becomes (c, d); (b, c) moves to f1, (a, d) to f0.
    edges.erase(it);
    edges[std::minmax(c, d)] = {f0, f1};
    for (auto& g : edges[std::minmax(b, c)])
      if (g == f0) g = f1;
    for (auto& g : edges[std::minmax(a, d)])
      if (g == f1) g = f0;
    ++done;
  }
  std::bernoulli_distribution coin(split_fraction);
  std::vector<char> split(size_t(m.numFaces()));
  for (auto& x : split) x = coin(rng);
  return splitFaces(s, r, split);  // flipped faces are off the source and stay unsplit
}

Retriangulation removePatches(const SurfaceMesh& s, double remove_fraction, uint64_t seed) {
  std::mt19937_64 rng(seed);
  const int64_t nf = s.numFaces();
  std::map<std::pair<int32_t, int32_t>, std::vector<int32_t>> edge_faces;
  for (int32_t f = 0; f < nf; ++f)
    for (int c = 0; c < 3; ++c) edge_faces[std::minmax(s.F(f, c), s.F(f, (c + 1) % 3))].push_back(f);
  std::vector<std::vector<int32_t>> adjacent(static_cast<size_t>(nf));
  for (const auto& [e, faces] : edge_faces)
    for (int32_t f : faces)
      for (int32_t g : faces)
        if (f != g) adjacent[size_t(f)].push_back(g);
  std::vector<char> removed(static_cast<size_t>(nf), 0);
  int64_t count = 0;
  const int64_t target = int64_t(remove_fraction * double(nf));
  std::uniform_int_distribution<int32_t> pick(0, int32_t(nf - 1));
  for (int attempts = 0; count < target && attempts < 100 * (target + 1); ++attempts) {
    // One patch: breadth-first from a random face, a third of what is left to remove (at least 1).
    const int64_t size = std::max<int64_t>(1, (target - count + 2) / 3);
    std::vector<int32_t> frontier{pick(rng)};
    int64_t grown = 0;
    for (size_t q = 0; q < frontier.size() && grown < size; ++q) {
      const int32_t f = frontier[q];
      if (removed[size_t(f)]) continue;
      removed[size_t(f)] = 1;
      ++grown;
      for (int32_t g : adjacent[size_t(f)])
        if (!removed[size_t(g)]) frontier.push_back(g);
    }
    count += grown;  // a seed already removed grows nothing: the next attempt picks another
  }
  // Largest component of what remains (by face adjacency).
  geometry::DisjointSets sets(nf);
  for (int32_t f = 0; f < nf; ++f)
    for (int32_t g : adjacent[size_t(f)])
      if (!removed[size_t(f)] && !removed[size_t(g)]) sets.unite(f, g);
  std::vector<char> keep(static_cast<size_t>(nf));
  for (int32_t f = 0; f < nf; ++f) keep[size_t(f)] = !removed[size_t(f)];
  keepLargestGroup(&keep, [&](int32_t f) { return sets.find(f); });
  return keptFaces(s, keep);
}

Retriangulation removeRandomFaces(const SurfaceMesh& s, double remove_fraction, uint64_t seed) {
  if (!(remove_fraction >= 0.0 && remove_fraction < 1.0)) {
    throw std::invalid_argument(absl::StrCat("removeRandomFaces: fraction ", remove_fraction, " is outside [0, 1)"));
  }
  std::mt19937_64 rng(seed);
  const int64_t nf = s.numFaces();
  const int64_t target = std::clamp<int64_t>(std::llround(remove_fraction * double(nf)), 0, nf);
  std::vector<int32_t> order(static_cast<size_t>(nf));
  for (int32_t f = 0; f < nf; ++f) order[size_t(f)] = f;
  // Partial Fisher-Yates: the first `target` entries are a uniform sample without replacement.
  for (int64_t i = 0; i < target; ++i) {
    const int64_t j = std::uniform_int_distribution<int64_t>(i, nf - 1)(rng);
    std::swap(order[size_t(i)], order[size_t(j)]);
  }
  std::vector<char> keep(static_cast<size_t>(nf), 1);
  for (int64_t i = 0; i < target; ++i) keep[size_t(order[size_t(i)])] = 0;
  // Largest component of what remains, by shared vertices (geometry::vertexComponents' notion).
  geometry::DisjointSets sets(s.numVertices());
  for (int32_t f = 0; f < nf; ++f) {
    if (!keep[size_t(f)]) continue;
    sets.unite(s.F(f, 0), s.F(f, 1));
    sets.unite(s.F(f, 0), s.F(f, 2));
  }
  keepLargestGroup(&keep, [&](int32_t f) { return sets.find(s.F(f, 0)); });
  return keptFaces(s, keep);
}

}  // namespace meshattn::train
