#pragma once
// Iso-surface extraction from any SdfField on a regular grid restricted to observed space, processed block
// by block so memory stays bounded whatever the map size.
//
// Which cells are meshed: the grid is a refinement of the leaf grid (its spacing divides the leaf edge and
// its points sit on multiples of the spacing), so every cell lies inside exactly one leaf, and a cell is
// meshed exactly when its leaf is allocated. Its corners then lie on the closed box of that leaf, where the
// field is defined (SdfField: observed space is the union of the closed leaf boxes), so a surface near a
// leaf face is meshed whatever the neighbouring leaf holds. A requested resolution that does not divide
// the leaf is rounded down to the next spacing that does (0.07 m in 0.2 m leaves gives 0.2 / 3 m).
// Coarser than a leaf, a cell is meshed when its 8 corners are observed.
//
// Two triangulations, both watertight across cells:
// - marching cubes (the default; Lorensen's cases with the table PCL ships, which resolves every ambiguous
//   face by the corner signs alone, so the two cells sharing a face always cut it the same way);
// - marching tetrahedra: each cell split into the 6 Kuhn tetrahedra along the main diagonal, no ambiguous
//   cases at all, about 3x the triangles of marching cubes (862 against 288 per m^2 on a city map).
#include <optional>
#include <string>

#include "dnmap/mesh.hpp"
#include "dnmap/sdf_field.hpp"

namespace dnmap {

enum class MeshMethod { kMarchingCubes, kMarchingTetrahedra };

struct MesherConfig {
  float resolution = 0.1f;            // m, requested grid spacing (paper: 10 cm); see mesh_spacing()
  MeshMethod method = MeshMethod::kMarchingCubes;
  int min_component_triangles = 0;  // connected pieces with fewer triangles are removed (0 keeps all)
  int block_cells = 32;               // cells per block edge; a block's grid values are all that is held
  std::optional<Aabb> box;            // default: the bounds of the allocated leaves
  bool observed_only = true;          // mesh only observed space (false: every cell of the box)
  void validate() const;              // throws dnmap::Error naming the field
};

// "cubes" / "tetrahedra"; parse throws dnmap::Error naming the allowed values.
const char* mesh_method_name(MeshMethod method);
MeshMethod parse_mesh_method(const std::string& name);

// The grid spacing the mesher uses for `resolution` over leaves of edge `leaf`: leaf / ceil(leaf /
// resolution) up to the leaf, whole multiples of the leaf above it.
double mesh_spacing(float leaf, float resolution);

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
