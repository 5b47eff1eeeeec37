#include "train/surface_projection.h"

#include <algorithm>
#include <array>
#include <limits>
#include <stdexcept>
#include <unsupported/Eigen/BVH>
#include <utility>

namespace meshattn::train {

namespace {

// The closest point of segment [a, b] to p, as the weight t of b (1 - t of a).
double closestOnSegment(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  const Eigen::Vector3d ab = b - a;
  const double l2 = ab.squaredNorm();
  return l2 > 0 ? std::clamp((p - a).dot(ab) / l2, 0.0, 1.0) : 0.0;
}

}  // namespace

// Ericson, "Real-Time Collision Detection", 5.1.5: the Voronoi regions of the vertices, then of
// the edges, then the face, so every weight is non-negative by construction.
Eigen::Vector3d closestOnTriangle(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                  const Eigen::Vector3d& c) {
  const Eigen::Vector3d ab = b - a, ac = c - a, ap = p - a;
  if (ab.cross(ac).squaredNorm() <= 1e-30 * std::max(ab.squaredNorm(), ac.squaredNorm()) * ac.squaredNorm()) {
    // Degenerate: the closest point of the three edges.
    const std::array<std::pair<int, int>, 3> edges = {{{0, 1}, {1, 2}, {2, 0}}};
    const std::array<const Eigen::Vector3d*, 3> x = {&a, &b, &c};
    Eigen::Vector3d best = Eigen::Vector3d::Unit(0);
    double best_d = std::numeric_limits<double>::infinity();
    for (const auto& [i, j] : edges) {
      const double t = closestOnSegment(p, *x[size_t(i)], *x[size_t(j)]);
      const double d = (p - ((1 - t) * *x[size_t(i)] + t * *x[size_t(j)])).squaredNorm();
      if (d < best_d) {
        best_d = d;
        best.setZero();
        best[i] = 1 - t;
        best[j] = t;
      }
    }
    return best;
  }
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) return {1, 0, 0};
  const Eigen::Vector3d bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return {0, 1, 0};
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) {
    const double v = d1 / (d1 - d3);
    return {1 - v, v, 0};
  }
  const Eigen::Vector3d cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return {0, 0, 1};
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) {
    const double w = d2 / (d2 - d6);
    return {1 - w, 0, w};
  }
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
    const double w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
    return {0, 1 - w, w};
  }
  const double denominator = 1.0 / (va + vb + vc);
  const double v = vb * denominator, w = vc * denominator;
  return {1 - v - w, v, w};
}

struct SurfaceProjection::Tree {
  Eigen::KdBVH<double, 3, int> bvh;
};

namespace {

// Face f's closest point to q.
SurfaceProjection::Hit faceHit(const geometry::SurfaceMesh& s, int32_t f, const Eigen::Vector3d& q) {
  const Eigen::Vector3d a = s.V.row(s.F(f, 0)), b = s.V.row(s.F(f, 1)), c = s.V.row(s.F(f, 2));
  const Eigen::Vector3d w = closestOnTriangle(q, a, b, c);
  const Eigen::Vector3d x = w[0] * a + w[1] * b + w[2] * c;
  return {{f, w}, x, (x - q).squaredNorm()};
}

}  // namespace

SurfaceProjection::SurfaceProjection(const geometry::SurfaceMesh& surface)
    : surface_(surface), vertex_faces_(vertexFaces(surface)) {
  if (surface.numFaces() == 0) throw std::invalid_argument("SurfaceProjection: the surface has no faces");
  std::vector<int> faces(size_t(surface.numFaces()));
  std::vector<Eigen::AlignedBox3d> boxes(faces.size());
  for (int f = 0; f < surface.numFaces(); ++f) {
    faces[size_t(f)] = f;
    for (int c = 0; c < 3; ++c) boxes[size_t(f)].extend(surface.V.row(surface.F(f, c)).transpose());
  }
  tree_ = std::make_unique<Tree>();
  tree_->bvh.init(faces.begin(), faces.end(), boxes.begin(), boxes.end());
}

SurfaceProjection::~SurfaceProjection() = default;

SurfaceProjection::Hit SurfaceProjection::projectNear(const Eigen::Vector3d& query, int32_t face, int rings) const {
  if (face < 0 || face >= surface_.numFaces()) throw std::invalid_argument("SurfaceProjection: face out of range");
  // A few rings hold tens of faces: membership by a linear search, no #F-sized marks per query.
  std::vector<int32_t> near = {face}, frontier = {face};
  Hit best = faceHit(surface_, face, query);
  bool best_on_outer_ring = false;
  // Grows the region by one vertex ring; false once the whole component is in.
  auto grow = [&] {
    std::vector<int32_t> next;
    for (int32_t f : frontier)
      for (int c = 0; c < 3; ++c)
        for (int32_t g : vertex_faces_[size_t(surface_.F(f, c))])
          if (std::find(near.begin(), near.end(), g) == near.end()) {
            near.push_back(g);
            next.push_back(g);
          }
    best_on_outer_ring = false;
    for (int32_t g : next) {
      const Hit h = faceHit(surface_, g, query);
      if (h.squared_distance < best.squared_distance) {
        best = h;
        best_on_outer_ring = true;
      }
    }
    frontier = std::move(next);
    return !frontier.empty();
  };
  // A closest point on the outermost ring may be the region's edge rather than the surface's:
  // the search widens three rings at a time while the region has fewer than 12 (clamping many
  // points onto one boundary edge would make flat triangles).
  int grown = 0;
  auto growTo = [&](int target) {
    while (grown < target && grow()) ++grown;
    return grown == target;
  };
  bool more = growTo(rings);
  for (int target = rings; more && best_on_outer_ring && target < 12;) {
    target += 3;
    more = growTo(target);
  }
  return best;
}

SurfaceProjection::Hit SurfaceProjection::project(const Eigen::Vector3d& query) const {
  // BVMinimize visits the boxes nearest first and prunes those farther than the best face so far.
  struct Minimizer {
    typedef double Scalar;
    const geometry::SurfaceMesh& s;
    const Eigen::Vector3d& q;
    Hit best;
    double minimumOnVolume(const Eigen::AlignedBox3d& box) const { return box.squaredExteriorDistance(q); }
    double minimumOnObject(int f) {
      const Hit h = faceHit(s, f, q);
      if (best.point.face < 0 || h.squared_distance < best.squared_distance) best = h;
      return h.squared_distance;
    }
  } m{surface_, query, {}};
  if (surface_.numFaces() == 1) {
    m.minimumOnObject(0);  // a one-face tree has no root box
  } else {
    Eigen::BVMinimize(tree_->bvh, m);
  }
  return m.best;
}

}  // namespace meshattn::train
