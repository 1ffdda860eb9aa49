#pragma once
// A bounding volume hierarchy over a triangle mesh for closest-hit ray casting: the LiDAR simulator's
// engine, and a general "what does this ray see" query for tests and tools.
#include <cstdint>
#include <limits>
#include <span>
#include <vector>

#include "dnmap/mesh.hpp"

namespace dnmap {

struct Ray {
  Vec3f origin = Vec3f::Zero();
  Vec3f direction = Vec3f::UnitX();  // need not be unit length: t is then in units of |direction|
};

struct RayHit {
  float t = std::numeric_limits<float>::infinity();  // origin + t * direction is the hit point
  int triangle = -1;                                 // index into the mesh's triangles; -1 on a miss
  bool hit() const { return triangle >= 0; }
};

class Bvh {
 public:
  // Binned SAH build over every non-degenerate triangle of `mesh`; the mesh is not referenced afterwards.
  explicit Bvh(const TriangleMesh& mesh);

  // Closest hit with t in (t_min, t_max). Watertight: a ray through a shared edge or vertex hits
  // one of the triangles that share it, so rays never leak through closed meshes.
  RayHit intersect(const Ray& ray, float t_max = std::numeric_limits<float>::infinity(),
                   float t_min = 0.0f) const;
  // Many rays at once, in parallel (OpenMP); hits[i] belongs to rays[i].
  void intersect(std::span<const Ray> rays, std::span<RayHit> hits,
                 float t_max = std::numeric_limits<float>::infinity(), float t_min = 0.0f) const;

  // Unit normal of a triangle of the original mesh, by its counter-clockwise winding.
  Vec3f normal(int triangle) const;
  const Aabb& bounds() const { return bounds_; }
  size_t triangle_count() const { return tris_.size(); }
  size_t node_count() const { return nodes_.size(); }
  int depth() const { return depth_; }

 private:
  struct Node {
    Vec3f lo, hi;
    int32_t first;  // leaf: first triangle slot; inner: index of the right child (left is this + 1)
    int32_t count;  // triangles in a leaf; 0 for an inner node
  };
  struct Tri {
    Vec3f a, b, c;
    int32_t id;  // index in the original mesh
  };

  int build(std::vector<int>& order, std::vector<Aabb>& boxes, std::vector<Vec3f>& centroids, int begin,
            int end, int level);

  std::vector<Node> nodes_;
  std::vector<Tri> tris_;
  std::vector<Vec3f> normals_;  // by original triangle index
  Aabb bounds_;
  int depth_ = 0;
};

}  // namespace dnmap
