#include "dnmap/viewer/mesh_codec.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>

namespace dnmap::viewer {

namespace {

constexpr size_t kHeader = 52, kRemoved = 20;

template <class T>
void put(std::string& out, size_t offset, T value) {
  std::memcpy(out.data() + offset, &value, sizeof(T));  // x86 and the browser are little-endian
}

template <class T>
T get(const std::string& in, size_t offset) {
  if (offset + sizeof(T) > in.size()) throw Error("viewer message truncated at byte " + std::to_string(offset));
  T v;
  std::memcpy(&v, in.data() + offset, sizeof(T));
  return v;
}

size_t pad4(size_t n) { return (n + 3) & ~size_t(3); }

void put_key(std::string& out, MessageKind kind, bool wide, const RegionKey& r, uint64_t version) {
  out[0] = static_cast<char>(kind);
  out[1] = static_cast<char>(wide ? 1 : 0);
  put<int32_t>(out, 4, r.x);
  put<int32_t>(out, 8, r.y);
  put<uint64_t>(out, 12, version);
}

}  // namespace

std::vector<Vec3f> vertex_normals(const TriangleMesh& mesh) {
  std::vector<Vec3f> n(mesh.vertices.size(), Vec3f::Zero());
  for (const auto& t : mesh.triangles) {
    const Vec3f& a = mesh.vertices[t[0]];
    const Vec3f face = (mesh.vertices[t[1]] - a).cross(mesh.vertices[t[2]] - a);  // |face| = 2 * area
    for (int k = 0; k < 3; ++k) n[t[k]] += face;
  }
  for (auto& v : n) {
    const float len = v.norm();
    v = len > 0 ? Vec3f(v / len) : Vec3f::Zero();
  }
  return n;
}

std::string encode_region_removed(const RegionKey& region, uint64_t tile_version) {
  std::string out(kRemoved, '\0');
  put_key(out, MessageKind::region_removed, false, region, tile_version);
  return out;
}

std::string encode_region_mesh(const RegionKey& region, uint64_t tile_version, const TriangleMesh& mesh) {
  const size_t nv = mesh.vertices.size(), nt = mesh.triangles.size();
  const bool wide = nv > 65536;
  const size_t normals_at = pad4(kHeader + 6 * nv), indices_at = pad4(normals_at + 3 * nv);
  std::string out(indices_at + 3 * nt * (wide ? 4 : 2), '\0');
  put_key(out, MessageKind::region_mesh, wide, region, tile_version);
  put<uint32_t>(out, 20, static_cast<uint32_t>(nv));
  put<uint32_t>(out, 24, static_cast<uint32_t>(nt));
  Aabb box;
  for (const auto& v : mesh.vertices) box.extend(v);
  if (nv == 0) box.min = box.max = Vec3f::Zero();
  const Vec3f step = ((box.max - box.min) / 65535.0f).cwiseMax(Vec3f::Constant(1e-6f));
  for (int k = 0; k < 3; ++k) {
    put<float>(out, 28 + 4 * k, box.min[k]);
    put<float>(out, 40 + 4 * k, step[k]);
  }
  const std::vector<Vec3f> normals = vertex_normals(mesh);
  for (size_t i = 0; i < nv; ++i) {
    for (int k = 0; k < 3; ++k) {
      const float q = std::round((mesh.vertices[i][k] - box.min[k]) / step[k]);
      put<uint16_t>(out, kHeader + 6 * i + 2 * k, static_cast<uint16_t>(std::clamp(q, 0.0f, 65535.0f)));
      out[normals_at + 3 * i + k] = static_cast<char>(static_cast<int8_t>(std::lround(normals[i][k] * 127.0f)));
    }
  }
  for (size_t t = 0; t < nt; ++t)
    for (int k = 0; k < 3; ++k) {
      const auto index = static_cast<uint32_t>(mesh.triangles[t][k]);
      if (wide)
        put<uint32_t>(out, indices_at + 4 * (3 * t + k), index);
      else
        put<uint16_t>(out, indices_at + 2 * (3 * t + k), static_cast<uint16_t>(index));
    }
  return out;
}

RegionMesh decode_region_message(const std::string& in) {
  RegionMesh m;
  const auto kind = get<uint8_t>(in, 0);
  const bool wide = (get<uint8_t>(in, 1) & 1) != 0;
  m.region = {get<int32_t>(in, 4), get<int32_t>(in, 8)};
  m.tile_version = get<uint64_t>(in, 12);
  if (kind == static_cast<uint8_t>(MessageKind::region_removed)) {
    m.removed = true;
    return m;
  }
  if (kind != static_cast<uint8_t>(MessageKind::region_mesh))
    throw Error("unknown viewer message kind " + std::to_string(kind));
  const size_t nv = get<uint32_t>(in, 20), nt = get<uint32_t>(in, 24);
  const size_t normals_at = pad4(kHeader + 6 * nv), indices_at = pad4(normals_at + 3 * nv);
  if (in.size() != indices_at + 3 * nt * (wide ? 4 : 2)) throw Error("viewer message size does not match its counts");
  Vec3f origin;
  for (int k = 0; k < 3; ++k) origin[k] = get<float>(in, 28 + 4 * k), m.step[k] = get<float>(in, 40 + 4 * k);
  m.positions.resize(nv);
  m.normals.resize(nv);
  for (size_t i = 0; i < nv; ++i)
    for (int k = 0; k < 3; ++k) {
      m.positions[i][k] = origin[k] + static_cast<float>(get<uint16_t>(in, kHeader + 6 * i + 2 * k)) * m.step[k];
      m.normals[i][k] = static_cast<float>(static_cast<int8_t>(in[normals_at + 3 * i + k])) / 127.0f;
    }
  m.triangles.resize(nt);
  for (size_t t = 0; t < nt; ++t)
    for (int k = 0; k < 3; ++k) {
      const size_t at = wide ? indices_at + 4 * (3 * t + k) : indices_at + 2 * (3 * t + k);
      const uint32_t index = wide ? get<uint32_t>(in, at) : get<uint16_t>(in, at);
      if (index >= nv) throw Error("viewer message: index " + std::to_string(index) + " out of range");
      m.triangles[t][k] = static_cast<int>(index);
    }
  return m;
}

}  // namespace dnmap::viewer
