// PCD (Point Cloud Data, PCL's format, versions 0.6 and 0.7): the header checked in full before anything is
// allocated for what it claims, then the x, y, z of every point from an ascii, binary or binary_compressed
// body. Our own reader: PCL's PCDReader crashes on an empty file and trusts the header's sizes.
#include <pcl/io/lzf.h>

#include <cctype>
#include <cmath>
#include <cstring>
#include <fstream>
#include <functional>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

#include "dnmap/dataset.hpp"

namespace dnmap {
namespace {

constexpr uint64_t kMaxPoints = 100'000'000;
constexpr size_t kMaxFields = 256;
constexpr uint64_t kMaxCount = 1u << 16;  // values of one field per point
constexpr size_t kMaxValues = 4096;       // values of all fields per point

struct Field {
  std::string name;
  size_t size = 0;
  char type = 0;
  uint64_t count = 1;
  size_t offset = 0;  // in a point (binary) or value index (ascii)
};

double value_at(const char* p, const Field& f) {
  auto as = [p]<typename T>(T) {
    T v;
    std::memcpy(&v, p, sizeof v);
    return static_cast<double>(v);
  };
  if (f.type == 'F') return f.size == 4 ? as(float{}) : as(double{});
  if (f.type == 'I') {
    if (f.size == 1) return as(int8_t{});
    if (f.size == 2) return as(int16_t{});
    if (f.size == 4) return as(int32_t{});
    return as(int64_t{});
  }
  if (f.size == 1) return as(uint8_t{});
  if (f.size == 2) return as(uint16_t{});
  if (f.size == 4) return as(uint32_t{});
  return as(uint64_t{});
}

float to_float(double v) {
  // A finite double beyond float's range is no coordinate: it becomes non-finite (and is dropped).
  if (std::isfinite(v) && std::fabs(v) > std::numeric_limits<float>::max())
    return std::numeric_limits<float>::infinity();
  return static_cast<float>(v);
}

// What the header says, checked: the fields (with their offsets), the body's encoding and where it
// starts, the points.
struct PcdHeader {
  std::vector<Field> fields;
  std::string mode;  // ascii, binary, binary_compressed
  size_t body = 0;   // where the body starts in the file
  size_t n = 0;      // points
  size_t point_size = 0, values = 0;
  int ix = -1, iy = -1, iz = -1;
};

using Fail = std::function<Error(const std::string&)>;

PcdHeader read_header(const std::string& data, const Fail& fail) {
  std::vector<Field> fields;
  std::vector<size_t> sizes;
  std::vector<char> types;
  std::vector<uint64_t> counts;
  uint64_t width = 0, height = 1, points = 0;
  bool have_points = false;
  std::string mode;
  size_t pos = 0;
  int line_no = 0;
  const auto number = [&](const std::string& word, uint64_t most) {
    if (word.empty() || word.find_first_not_of("0123456789") != std::string::npos || word.size() > 12)
      throw fail("line " + std::to_string(line_no) + ": '" + word.substr(0, 20) + "' is not a count");
    const uint64_t v = std::stoull(word);
    if (v > most) throw fail("line " + std::to_string(line_no) + ": " + word + " is above " + std::to_string(most));
    return v;
  };
  while (mode.empty()) {
    if (pos >= data.size()) throw fail("the header ends without a DATA line");
    size_t end = data.find('\n', pos);
    if (end == std::string::npos) end = data.size();
    std::istringstream line(data.substr(pos, end - pos));
    pos = std::min(end + 1, data.size());
    ++line_no;
    std::string key, word;
    if (!(line >> key) || key[0] == '#') continue;
    std::vector<std::string> words;
    while (line >> word) {
      if (words.size() >= kMaxFields) throw fail("line " + std::to_string(line_no) + " is too long");
      words.push_back(word);
    }
    if (key == "VERSION" || key == "VIEWPOINT") continue;
    if (key == "FIELDS" || key == "COLUMNS") {
      if (words.empty()) throw fail("FIELDS names none");
      fields.clear();
      for (const auto& w : words) fields.push_back({w});
    } else if (key == "SIZE") {
      sizes.clear();
      for (const auto& w : words) {
        const auto s = number(w, 8);
        if (s != 1 && s != 2 && s != 4 && s != 8) throw fail("SIZE " + w + " is not 1, 2, 4 or 8");
        sizes.push_back(static_cast<size_t>(s));
      }
    } else if (key == "TYPE") {
      types.clear();
      for (const auto& w : words) {
        if (w != "F" && w != "I" && w != "U") throw fail("TYPE '" + w.substr(0, 20) + "' is not F, I or U");
        types.push_back(w[0]);
      }
    } else if (key == "COUNT") {
      counts.clear();
      for (const auto& w : words) {
        counts.push_back(number(w, kMaxCount));
        if (counts.back() == 0) throw fail("COUNT 0");
      }
    } else if (key == "WIDTH") {
      if (words.size() != 1) throw fail("WIDTH needs one number");
      width = number(words[0], kMaxPoints);
    } else if (key == "HEIGHT") {
      if (words.size() != 1) throw fail("HEIGHT needs one number");
      height = number(words[0], kMaxPoints);
    } else if (key == "POINTS") {
      if (words.size() != 1) throw fail("POINTS needs one number");
      points = number(words[0], kMaxPoints);
      have_points = true;
    } else if (key == "DATA") {
      if (words.size() != 1 || (words[0] != "ascii" && words[0] != "binary" && words[0] != "binary_compressed"))
        throw fail("DATA must be ascii, binary or binary_compressed");
      mode = words[0];
    } else {
      throw fail("line " + std::to_string(line_no) + ": unknown header key '" + key.substr(0, 20) + "'");
    }
  }
  if (fields.empty()) throw fail("no FIELDS line");
  if (sizes.size() != fields.size() || types.size() != fields.size())
    throw fail("FIELDS, SIZE and TYPE name different numbers of fields");
  if (!counts.empty() && counts.size() != fields.size()) throw fail("COUNT has a value per field or none");
  if (width * height > kMaxPoints) throw fail("WIDTH x HEIGHT is above " + std::to_string(kMaxPoints));
  if (!have_points) points = width * height;
  if (points != width * height) throw fail("POINTS is not WIDTH x HEIGHT");
  size_t point_size = 0, values = 0;
  int ix = -1, iy = -1, iz = -1;
  for (size_t i = 0; i < fields.size(); ++i) {
    Field& f = fields[i];
    f.size = sizes[i];
    f.type = types[i];
    if (f.type == 'F' && f.size != 4 && f.size != 8) throw fail("a float field of " + std::to_string(f.size) + " bytes");
    f.count = counts.empty() ? 1 : counts[i];
    f.offset = mode == "ascii" ? values : point_size;
    point_size += f.size * f.count;
    values += f.count;
    if (f.name == "x") ix = static_cast<int>(i);
    if (f.name == "y") iy = static_cast<int>(i);
    if (f.name == "z") iz = static_cast<int>(i);
  }
  if (ix < 0 || iy < 0 || iz < 0) throw fail("no x, y and z fields");
  if (values > kMaxValues) throw fail(std::to_string(values) + " values per point (at most " + std::to_string(kMaxValues) + ")");
  PcdHeader h;
  h.fields = std::move(fields);
  h.mode = mode;
  h.body = pos;
  h.n = static_cast<size_t>(points);
  h.point_size = point_size;
  h.values = values;
  h.ix = ix, h.iy = iy, h.iz = iz;
  return h;
}

std::vector<Vec3f> read_ascii(const std::string& data, const PcdHeader& h, const Fail& fail) {
  const std::vector<Field>& fields = h.fields;
  const size_t n = h.n, values = h.values;
  const int ix = h.ix, iy = h.iy, iz = h.iz;
  size_t pos = h.body;
  std::vector<Vec3f> out;
  // At least one character and a separator per value: a header cannot claim more than the body holds.
  if (n > 0 && (data.size() - pos) / (2 * values) + 1 < n) throw fail("POINTS claims more points than the file holds");
  out.reserve(n);
  std::vector<double> v(values);
  while (pos < data.size() && out.size() < n) {
    size_t end = data.find('\n', pos);
    if (end == std::string::npos) end = data.size();
    const char* p = data.data() + pos;
    const char* const stop = data.data() + end;
    pos = end + 1;
    size_t k = 0;
    while (true) {
      while (p < stop && std::isspace(static_cast<unsigned char>(*p))) ++p;
      if (p >= stop) break;
      const char* tok_end = p;
      while (tok_end < stop && !std::isspace(static_cast<unsigned char>(*tok_end))) ++tok_end;
      if (k == values) throw fail("a point with more than " + std::to_string(values) + " values");
      const std::string tok(p, tok_end);
      char* used = nullptr;
      v[k++] = std::strtod(tok.c_str(), &used);
      if (used != tok.c_str() + tok.size()) throw fail("'" + tok.substr(0, 20) + "' is not a number");
      p = tok_end;
    }
    if (k == 0) continue;  // a blank line
    if (k != values) throw fail("point " + std::to_string(out.size()) + " has " + std::to_string(k) + " values, not " + std::to_string(values));
    out.emplace_back(to_float(v[fields[static_cast<size_t>(ix)].offset]), to_float(v[fields[static_cast<size_t>(iy)].offset]),
                     to_float(v[fields[static_cast<size_t>(iz)].offset]));
  }
  if (out.size() != n) throw fail("the body holds " + std::to_string(out.size()) + " of " + std::to_string(n) + " points");
  return out;
}

std::vector<Vec3f> read_binary(const std::string& data, const PcdHeader& h, const Fail& fail) {
  const std::vector<Field>& fields = h.fields;
  const size_t n = h.n, point_size = h.point_size, pos = h.body;
  const int ix = h.ix, iy = h.iy, iz = h.iz;
  std::vector<Vec3f> out;
  if ((data.size() - pos) / point_size < n) throw fail("the binary body is shorter than POINTS x point size");
  out.reserve(n);
  for (size_t i = 0; i < n; ++i) {
    const char* p = data.data() + pos + i * point_size;
    out.emplace_back(to_float(value_at(p + fields[static_cast<size_t>(ix)].offset, fields[static_cast<size_t>(ix)])),
                     to_float(value_at(p + fields[static_cast<size_t>(iy)].offset, fields[static_cast<size_t>(iy)])),
                     to_float(value_at(p + fields[static_cast<size_t>(iz)].offset, fields[static_cast<size_t>(iz)])));
  }
  return out;
}

std::vector<Vec3f> read_compressed(const std::string& data, const PcdHeader& h, const Fail& fail) {
  const std::vector<Field>& fields = h.fields;
  const size_t n = h.n, point_size = h.point_size;
  size_t pos = h.body;
  std::vector<Vec3f> out;
  // u32 compressed size, u32 uncompressed size, LZF; the body is field after field (all x, then all y...).
  if (data.size() - pos < 8) throw fail("the compressed body has no sizes");
  uint32_t packed = 0, unpacked = 0;
  std::memcpy(&packed, data.data() + pos, 4);
  std::memcpy(&unpacked, data.data() + pos + 4, 4);
  pos += 8;
  if (packed > data.size() - pos) throw fail("the compressed body is shorter than its size says");
  if (static_cast<uint64_t>(unpacked) != static_cast<uint64_t>(n) * point_size)
    throw fail("the uncompressed size is not POINTS x point size");
  // LZF expands at most about 100-fold: a small file cannot claim a huge body (a bomb).
  if (unpacked > 128ull * packed + 1024) throw fail("the compressed body claims an implausible size");
  std::vector<char> body(unpacked);
  if (unpacked > 0 && pcl::lzfDecompress(data.data() + pos, packed, body.data(), unpacked) != unpacked)
    throw fail("the compressed body does not decompress to its size");
  const auto column = [&](int f, size_t i) {
    const Field& field = fields[static_cast<size_t>(f)];
    return to_float(value_at(body.data() + field.offset * n + i * field.size * field.count, field));
  };
  out.reserve(n);
  for (size_t i = 0; i < n; ++i) out.emplace_back(column(h.ix, i), column(h.iy, i), column(h.iz, i));
  return out;
}

}  // namespace

std::vector<Vec3f> read_pcd(const std::filesystem::path& path, std::size_t* dropped) {
  const std::string file = path.string();
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error("cannot open scan '" + file + "'");
  const std::string data((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const Fail fail = [&](const std::string& why) { return Error(file + ": malformed PCD: " + why); };
  const PcdHeader header = read_header(data, fail);
  std::vector<Vec3f> out = header.mode == "ascii"    ? read_ascii(data, header, fail)
                           : header.mode == "binary" ? read_binary(data, header, fail)
                                                     : read_compressed(data, header, fail);
  const std::size_t before = out.size();
  std::erase_if(out, [](const Vec3f& p) { return !p.allFinite(); });
  if (dropped) *dropped = before - out.size();
  return out;
}

}  // namespace dnmap
