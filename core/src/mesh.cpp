#include "dnmap/mesh.hpp"

#include <algorithm>
#include <array>
#include <bit>
#include <cstring>
#include <fstream>
#include <limits>
#include <sstream>
#include <string>

namespace dnmap {

Aabb TriangleMesh::bounds() const {
  Aabb box;
  for (const auto& v : vertices) box.extend(v);
  return box;
}

void TriangleMesh::append(const TriangleMesh& other) {
  const int offset = static_cast<int>(vertices.size());
  vertices.insert(vertices.end(), other.vertices.begin(), other.vertices.end());
  triangles.reserve(triangles.size() + other.triangles.size());
  for (const auto& t : other.triangles) triangles.push_back(t + Eigen::Vector3i::Constant(offset));
}

double TriangleMesh::surface_area() const {
  double area = 0.0;
  for (const auto& t : triangles) {
    const Vec3d a = vertices[t[0]].cast<double>(), b = vertices[t[1]].cast<double>(),
                c = vertices[t[2]].cast<double>();
    area += 0.5 * (b - a).cross(c - a).norm();
  }
  return area;
}

void write_ply(const std::filesystem::path& path, const TriangleMesh& mesh) {
  std::ofstream out(path, std::ios::binary);
  if (!out) throw Error("cannot open '" + path.string() + "' for writing");
  out << "ply\nformat binary_little_endian 1.0\ncomment written by dnmap\n"
      << "element vertex " << mesh.vertices.size()
      << "\nproperty float x\nproperty float y\nproperty float z\n"
      << "element face " << mesh.triangles.size() << "\nproperty list uchar int vertex_indices\nend_header\n";
  static_assert(std::endian::native == std::endian::little, "PLY writer assumes a little-endian host");
  for (const auto& v : mesh.vertices) out.write(reinterpret_cast<const char*>(v.data()), 3 * sizeof(float));
  std::vector<char> face(1 + 3 * sizeof(int32_t));
  face[0] = 3;
  for (const auto& t : mesh.triangles) {
    const int32_t idx[3] = {t[0], t[1], t[2]};
    std::memcpy(face.data() + 1, idx, sizeof(idx));
    out.write(face.data(), static_cast<std::streamsize>(face.size()));
  }
  if (!out) throw Error("failed writing '" + path.string() + "' (disk full?)");
}

namespace {

enum class Format { kAscii, kBinaryLE, kBinaryBE };

struct Property {
  std::string name;
  std::string type;        // scalar type, or the item type for lists
  std::string count_type;  // non-empty for lists
};

struct Element {
  std::string name;
  size_t count = 0;
  std::vector<Property> props;
};

size_t type_size(const std::string& t, const std::string& file) {
  if (t == "char" || t == "uchar" || t == "int8" || t == "uint8") return 1;
  if (t == "short" || t == "ushort" || t == "int16" || t == "uint16") return 2;
  if (t == "int" || t == "uint" || t == "float" || t == "int32" || t == "uint32" || t == "float32") return 4;
  if (t == "double" || t == "float64") return 8;
  throw Error(file + ": unknown PLY property type '" + t + "'");
}

class PlyReader {
 public:
  PlyReader(std::string data, size_t pos, Format fmt, std::string file)
      : data_(std::move(data)), pos_(pos), fmt_(fmt), file_(std::move(file)) {
    if (fmt_ == Format::kAscii) ascii_.str(data_.substr(pos_));
  }

  double read(const std::string& type) {
    if (fmt_ == Format::kAscii) {
      double v;
      if (!(ascii_ >> v)) throw Error(file_ + ": PLY body ends early or holds a non-number");
      return v;
    }
    const size_t n = type_size(type, file_);
    if (pos_ + n > data_.size()) throw Error(file_ + ": PLY body is truncated");
    std::array<unsigned char, 8> b{};
    std::memcpy(b.data(), data_.data() + pos_, n);
    pos_ += n;
    const bool swap = (fmt_ == Format::kBinaryBE) != (std::endian::native == std::endian::big);
    if (swap) std::reverse(b.begin(), b.begin() + static_cast<long>(n));
    auto as = [&b]<typename T>(T) {
      T v;
      std::memcpy(&v, b.data(), sizeof(T));
      return static_cast<double>(v);
    };
    if (type == "char" || type == "int8") return as(int8_t{});
    if (type == "uchar" || type == "uint8") return as(uint8_t{});
    if (type == "short" || type == "int16") return as(int16_t{});
    if (type == "ushort" || type == "uint16") return as(uint16_t{});
    if (type == "int" || type == "int32") return as(int32_t{});
    if (type == "uint" || type == "uint32") return as(uint32_t{});
    if (type == "float" || type == "float32") return as(float{});
    return as(double{});
  }

 private:
  std::string data_;
  size_t pos_;
  Format fmt_;
  std::string file_;
  std::istringstream ascii_;
};

TriangleMesh read_ply(const std::filesystem::path& path) {
  const std::string file = path.string();
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error("cannot open mesh '" + file + "'");
  std::string data((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const size_t end = data.find("end_header");
  if (data.rfind("ply", 0) != 0 || end == std::string::npos)
    throw Error(file + ": not a PLY file (no header)");
  size_t body = data.find('\n', end);
  if (body == std::string::npos) throw Error(file + ": PLY header is not terminated");
  ++body;

  std::istringstream header(data.substr(0, end));
  std::string line;
  Format fmt = Format::kAscii;
  std::vector<Element> elements;
  int line_no = 0;
  while (std::getline(header, line)) {
    ++line_no;
    std::istringstream ls(line);
    std::string word;
    ls >> word;
    if (word == "format") {
      std::string f;
      ls >> f;
      if (f == "ascii")
        fmt = Format::kAscii;
      else if (f == "binary_little_endian")
        fmt = Format::kBinaryLE;
      else if (f == "binary_big_endian")
        fmt = Format::kBinaryBE;
      else
        throw Error(file + ":" + std::to_string(line_no) + ": unknown PLY format '" + f + "'");
    } else if (word == "element") {
      Element e;
      long long count = -1;
      ls >> e.name >> count;
      if (count < 0) throw Error(file + ":" + std::to_string(line_no) + ": bad element count");
      e.count = static_cast<size_t>(count);
      elements.push_back(e);
    } else if (word == "property") {
      if (elements.empty()) throw Error(file + ":" + std::to_string(line_no) + ": property before element");
      Property p;
      std::string t;
      ls >> t;
      if (t == "list")
        ls >> p.count_type >> p.type >> p.name;
      else {
        p.type = t;
        ls >> p.name;
      }
      type_size(p.type, file);
      if (!p.count_type.empty()) type_size(p.count_type, file);
      elements.back().props.push_back(p);
    }
  }

  // Every element needs at least one byte (binary) or one character (ascii) per record.
  const size_t body_bytes = data.size() - body;
  for (const auto& e : elements)
    if (e.count > body_bytes)
      throw Error(file + ": element '" + e.name + "' claims more records than the file holds");

  TriangleMesh mesh;
  PlyReader reader(std::move(data), body, fmt, file);
  for (const auto& e : elements) {
    const bool is_vertex = e.name == "vertex", is_face = e.name == "face";
    int ix = -1, iy = -1, iz = -1;
    for (size_t i = 0; i < e.props.size(); ++i) {
      if (e.props[i].name == "x") ix = static_cast<int>(i);
      if (e.props[i].name == "y") iy = static_cast<int>(i);
      if (e.props[i].name == "z") iz = static_cast<int>(i);
    }
    if (is_vertex && (ix < 0 || iy < 0 || iz < 0)) throw Error(file + ": vertex element lacks x, y or z");
    if (is_vertex) mesh.vertices.reserve(e.count);
    for (size_t r = 0; r < e.count; ++r) {
      Vec3f v = Vec3f::Zero();
      for (size_t i = 0; i < e.props.size(); ++i) {
        const auto& p = e.props[i];
        if (p.count_type.empty()) {
          const double val = reader.read(p.type);
          if (static_cast<int>(i) == ix) v.x() = static_cast<float>(val);
          if (static_cast<int>(i) == iy) v.y() = static_cast<float>(val);
          if (static_cast<int>(i) == iz) v.z() = static_cast<float>(val);
          continue;
        }
        const double n_raw = reader.read(p.count_type);
        if (!(n_raw >= 0 && n_raw <= 1024))  // NaN too
          throw Error(file + ": face " + std::to_string(r) + " has a bad vertex count");
        const int n = static_cast<int>(n_raw);
        std::vector<int> idx(static_cast<size_t>(n));
        for (int k = 0; k < n; ++k) {
          // Checked before the conversion: a float or an unsigned index beyond int is out of any mesh.
          const double value = reader.read(p.type);
          if (!(value >= std::numeric_limits<int>::min() && value <= std::numeric_limits<int>::max()))
            throw Error(file + ": face " + std::to_string(r) + " has an index out of range");
          idx[static_cast<size_t>(k)] = static_cast<int>(value);
        }
        if (is_face && (p.name == "vertex_indices" || p.name == "vertex_index")) {
          for (int k = 1; k + 1 < n; ++k)
            mesh.triangles.emplace_back(idx[0], idx[static_cast<size_t>(k)], idx[static_cast<size_t>(k) + 1]);
        }
      }
      if (is_vertex) mesh.vertices.push_back(v);
    }
  }
  return mesh;
}

TriangleMesh read_obj(const std::filesystem::path& path) {
  const std::string file = path.string();
  std::ifstream in(path);
  if (!in) throw Error("cannot open mesh '" + file + "'");
  TriangleMesh mesh;
  std::string line;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    std::istringstream ls(line);
    std::string tag;
    ls >> tag;
    if (tag == "v") {
      Vec3f v;
      if (!(ls >> v.x() >> v.y() >> v.z()))
        throw Error(file + ":" + std::to_string(line_no) + ": bad vertex");
      mesh.vertices.push_back(v);
    } else if (tag == "f") {
      std::vector<int> idx;
      std::string tok;
      while (ls >> tok) {
        int i = 0;
        try {
          i = std::stoi(tok.substr(0, tok.find('/')));
        } catch (const std::exception&) {
          throw Error(file + ":" + std::to_string(line_no) + ": bad face index '" + tok + "'");
        }
        idx.push_back(i < 0 ? static_cast<int>(mesh.vertices.size()) + i : i - 1);  // OBJ is 1-based
      }
      if (idx.size() < 3)
        throw Error(file + ":" + std::to_string(line_no) + ": face with fewer than 3 vertices");
      for (size_t k = 1; k + 1 < idx.size(); ++k) mesh.triangles.emplace_back(idx[0], idx[k], idx[k + 1]);
    }
  }
  return mesh;
}

}  // namespace

std::vector<Vec3f> read_ply_vertices(const std::filesystem::path& path) {
  return read_ply(path).vertices;
}

TriangleMesh read_mesh(const std::filesystem::path& path) {
  std::string ext = path.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  TriangleMesh mesh;
  if (ext == ".ply")
    mesh = read_ply(path);
  else if (ext == ".obj")
    mesh = read_obj(path);
  else
    throw Error("'" + path.string() + "': unsupported mesh format (use .ply or .obj)");
  const int n = static_cast<int>(mesh.vertices.size());
  for (size_t t = 0; t < mesh.triangles.size(); ++t)
    for (int k = 0; k < 3; ++k)
      if (mesh.triangles[t][k] < 0 || mesh.triangles[t][k] >= n)
        throw Error(path.string() + ": triangle " + std::to_string(t) + " indexes vertex " +
                    std::to_string(mesh.triangles[t][k]) + " of " + std::to_string(n));
  for (const auto& v : mesh.vertices)
    if (!v.allFinite()) throw Error(path.string() + ": mesh has a non-finite vertex");
  return mesh;
}

}  // namespace dnmap
