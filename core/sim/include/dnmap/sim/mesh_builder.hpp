#pragma once
// Emits closed, outward-wound primitives (quads, boxes, cylinders, cones, spheres) into a TriangleMesh:
// the vocabulary the procedural city and analytic test scenes are written in.
#include <array>
#include <cstdint>
#include <limits>

#include "dnmap/mesh.hpp"

namespace dnmap {

// Faces of an axis-aligned box, for omitting the ones hidden against another solid.
enum BoxFace : uint8_t {
  kFaceMinX = 1,
  kFaceMaxX = 2,
  kFaceMinY = 4,
  kFaceMaxY = 8,
  kFaceMinZ = 16,
  kFaceMaxZ = 32,
  kAllFaces = 63
};

class MeshBuilder {
 public:
  // Quads longer than `max_edge` are split into a grid of cells no longer than that, so that large
  // flat surfaces still consist of triangles of bounded size.
  explicit MeshBuilder(TriangleMesh& out, float max_edge = std::numeric_limits<float>::infinity());

  // Local-to-world transform applied to everything emitted from now on (cars, trees are built locally).
  void set_transform(const Eigen::Isometry3f& t) { transform_ = t; }
  void reset_transform() { transform_.setIdentity(); }

  // One triangle, wound so that its normal points along `outward` (given in the local frame).
  void triangle(const Vec3f& a, const Vec3f& b, const Vec3f& c, const Vec3f& outward);
  // A planar quad a-b-c-d (in order around it), subdivided by max_edge, facing `outward`.
  void quad(const Vec3f& a, const Vec3f& b, const Vec3f& c, const Vec3f& d, const Vec3f& outward);
  // Axis-aligned box in the local frame; `faces` selects which sides are emitted.
  void box(const Vec3f& lo, const Vec3f& hi, uint8_t faces = kAllFaces);
  // A convex hexahedron from its corners in box order (bit 0: x, bit 1: y, bit 2: z of the box it
  // deforms), e.g. a car cabin with slanted windows. Faces are wound away from its centroid.
  void hexahedron(const std::array<Vec3f, 8>& corners, uint8_t faces = kAllFaces);
  // Closed cylinder along the local axis from `base` to `top`, as a prism over a regular polygon.
  void cylinder(const Vec3f& base, const Vec3f& top, float radius, int sides);
  // Closed cone (a pyramid over a regular polygon) standing on z.
  void cone(const Vec3f& base_center, float radius, float height, int sides);
  // Ellipsoid approximated by a subdivided icosahedron (20 * 4^subdivisions triangles).
  void ellipsoid(const Vec3f& center, const Vec3f& radii, int subdivisions);

 private:
  int vertex(const Vec3f& local);

  TriangleMesh& out_;
  float max_edge_;
  Eigen::Isometry3f transform_ = Eigen::Isometry3f::Identity();
};

}  // namespace dnmap
