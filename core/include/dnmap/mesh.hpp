#pragma once
// Triangle meshes: the ground truth of the simulator, the output of marching cubes, and their files.
#include <filesystem>
#include <vector>

#include "dnmap/types.hpp"

namespace dnmap {

struct TriangleMesh {
  std::vector<Vec3f> vertices;
  std::vector<Eigen::Vector3i> triangles;  // indices into vertices, counter-clockwise seen from outside

  bool empty() const { return triangles.empty(); }
  Aabb bounds() const;
  // Appends another mesh (indices shifted).
  void append(const TriangleMesh& other);
  double surface_area() const;
};

// Binary little-endian PLY with float vertices and int face lists.
void write_ply(const std::filesystem::path& path, const TriangleMesh& mesh);

// Reads PLY (ascii or binary little/big endian; float or double vertices; any integer face list,
// polygons fan-triangulated) or Wavefront OBJ (chosen by extension). Throws dnmap::Error naming the
// file and what is wrong; never trusts counts in the header beyond the bytes present.
TriangleMesh read_mesh(const std::filesystem::path& path);
// x, y, z of a PLY file's vertex element (a scan; faces are read past), non-finite ones included.
std::vector<Vec3f> read_ply_vertices(const std::filesystem::path& path);

}  // namespace dnmap
