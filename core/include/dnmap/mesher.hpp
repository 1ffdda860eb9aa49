#pragma once
// Iso-surface extraction from any SdfField: marching tetrahedra on a regular grid, restricted to
// observed space, processed block by block so memory stays bounded whatever the map size.
//
// Why tetrahedra rather than Lorensen's cube tables: each grid cell is split into the 6 tetrahedra of
// the Kuhn (Freudenthal) decomposition along the main diagonal, which needs no 256-entry table, has no
// ambiguous cases, and is watertight by construction because neighbouring cells split shared faces the
// same way. The price is about twice as many triangles as marching cubes at the same resolution.
#include <optional>

#include "dnmap/mesh.hpp"
#include "dnmap/sdf_field.hpp"

namespace dnmap {

struct MesherConfig {
  float resolution = 0.1f;            // m, grid spacing (paper: 10 cm)
  int min_component_triangles = 300;  // connected pieces with fewer triangles are removed (0 keeps all)
  int block_cells = 32;               // cells per block edge; a block's grid values are all that is held
  std::optional<Aabb> box;            // default: the bounds of the allocated leaves
  bool observed_only = true;          // a cell is meshed only when its 8 corners are observed
  void validate() const;              // throws dnmap::Error naming the field
};

// Zero level set of `field`, outward (positive SDF side) counter-clockwise triangles, vertices shared
// between triangles. Deterministic whatever the thread count.
TriangleMesh extract_mesh(const SdfField& field, const MesherConfig& config = {});

// Bounds of the union of allocated finest-level voxels (empty box when there are none).
Aabb leaf_bounds(const SdfField& field);

// The triangles with keep[t] set and only the vertices they use (in first-use order).
TriangleMesh select_triangles(const TriangleMesh& mesh, const std::vector<bool>& keep);

// Removes connected pieces (sharing vertices) with fewer than `min_triangles` triangles and the vertices
// no triangle uses any more.
void remove_small_components(TriangleMesh& mesh, int min_triangles);

}  // namespace dnmap
