#pragma once
// The ground truth of what a LiDAR actually sampled: the parts of a scene mesh near its returns (like
// MaiCity's ground truth, a cloud of observed surfaces), so recall measures what the mapper could have
// reconstructed rather than every triangle a single beam touched (a 1 m floor tile hit once would
// otherwise count whole).
#include <cstdint>
#include <unordered_map>
#include <vector>

#include "dnmap/mesh.hpp"

namespace dnmap {

class ObservedSurface {
 public:
  // Triangles are cut into pieces of at most `piece` metres a side; a piece is kept when a return lies
  // within `radius` of its centroid.
  // The mesh is referenced, not copied (scene meshes are large): it must outlive this object.
  explicit ObservedSurface(const TriangleMesh& mesh, float radius = 0.15f, float piece = 0.15f);
  ObservedSurface(TriangleMesh&&, float = 0.15f, float = 0.15f) = delete;

  // One return (world frame) reflected by mesh triangle `triangle`.
  void add(const Vec3f& point, int32_t triangle);
  size_t observed_triangles() const;
  // The kept pieces as a mesh (pieces share no vertices).
  TriangleMesh extract() const;

 private:
  struct CellKey {
    int32_t x, y, z;
    bool operator==(const CellKey&) const = default;
  };
  struct CellHash {
    size_t operator()(const CellKey& k) const;
  };
  CellKey cell_of(const Vec3f& p) const;
  bool near_return(const Vec3f& p) const;

  const TriangleMesh& mesh_;
  float radius_, piece_;
  std::vector<uint8_t> hit_;
  std::unordered_map<CellKey, std::vector<Vec3f>, CellHash> cells_;  // returns, binned by radius
};

}  // namespace dnmap
