#pragma once
// The viewer's WebSocket wire: one binary message per region mesh (quantised positions, int8 normals,
// 16- or 32-bit indices) and one per region removal. The page's decoder (web/viewer.js, decodeRegion) reads
// the same layout; docs/protocol.md ("Viewer stream") describes it. All integers little-endian.
//
//  offset size  field
//  0      1     kind: 1 = region mesh, 2 = region removed
//  1      1     flags: bit 0 = 32-bit indices
//  2      2     reserved (0)
//  4      4     region_x (int32)
//  8      4     region_y (int32)
//  12     8     tile_version (uint64)             -- a removal message ends here (20 bytes)
//  20     4     vertex count V
//  24     4     triangle count T
//  28     12    origin (3 x float32): the minimum corner of the mesh's bounds
//  40     12    step (3 x float32): metres per quantum on each axis (extent / 65535)
//  52     6V    positions, 3 x uint16 per vertex: p = origin + q * step
//  ..     3V    normals, 3 x int8 per vertex (unit normal * 127), after padding to 4 bytes
//  ..     ..    indices, 3 per triangle (uint16 when V <= 65536, else uint32), after padding to 4 bytes
#include <cstdint>
#include <string>
#include <vector>

#include "dnmap/mesh.hpp"
#include "dnmap/region_grid.hpp"

namespace dnmap::viewer {

enum class MessageKind : uint8_t { region_mesh = 1, region_removed = 2 };

struct RegionMesh {
  RegionKey region;
  uint64_t tile_version = 0;
  std::vector<Vec3f> positions;  // dequantised
  std::vector<Vec3f> normals;    // dequantised (unit length up to int8 rounding)
  std::vector<Eigen::Vector3i> triangles;
  Vec3f step = Vec3f::Zero();  // the quantisation step used (bounds the position error to step / 2)
  bool removed = false;
};

// Area-weighted vertex normals of a mesh (unit length; zero for a vertex no triangle with area uses).
std::vector<Vec3f> vertex_normals(const TriangleMesh& mesh);

std::string encode_region_mesh(const RegionKey& region, uint64_t tile_version, const TriangleMesh& mesh);
std::string encode_region_removed(const RegionKey& region, uint64_t tile_version);
// Throws dnmap::Error on a truncated or inconsistent message (an index out of range, an unknown kind).
RegionMesh decode_region_message(const std::string& bytes);

}  // namespace dnmap::viewer
