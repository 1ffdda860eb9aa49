// The .dnm model file and the SharedModel file: little-endian, versioned, CRC32C-checked.
//
// .dnm layout: "DNMP" | u32 format version | u64 body length | u32 CRC32C(body) | body
// body: config (leaf_size f32, levels u8, D u8, B u8, mode u8, H u16, sigma f32, efficient u8, seed u64,
//       from version 2 half_continuous u8, from version 3 interpolation u8: 0 smoothstep, 1 trilinear;
//       earlier versions were all smoothstep)
//       | u64 leaf count | u64 compressed length | zstd(varint deltas of the sorted finest-level Morton keys)
//       | decoder floats | per level: offsets floats, bias floats, packed codes (or shine features)
//       | continuous: binary16 values when half_continuous, else floats (version 1: always floats)
#include <fcntl.h>
#include <unistd.h>
#include <zstd.h>

#include <algorithm>
#include <bit>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <sstream>

#include "bounded_decode.hpp"
#include "dnmap/baked_map.hpp"
#include "dnmap/crc32c.hpp"
#include "dnmap/half.hpp"
#include "dnmap/morton.hpp"
#include "model_config_codec.hpp"
#include "dnmap/neural_map.hpp"

namespace dnmap {

static_assert(std::endian::native == std::endian::little, "the file formats are written in host order");

namespace {

constexpr char kMapMagic[4] = {'D', 'N', 'M', 'P'};
constexpr char kSharedMagic[4] = {'D', 'N', 'S', 'M'};
constexpr uint32_t kMapVersion = 3;     // versions 1 (no half_continuous) and 2 (no interpolation) are still read
constexpr uint32_t kSharedVersion = 2;  // version 1 (no interpolation: smoothstep) is still read
constexpr size_t kHeaderSize = 4 + 4 + 8 + 4;
constexpr uint64_t kMaxVarintBytes = 10;  // LEB128 of a 64-bit value

class Writer {
 public:
  template <typename T>
  void put(T v) {
    append(&v, sizeof(T));
  }
  void put_bytes(std::span<const uint8_t> b) { append(b.data(), b.size()); }
  void put_floats(std::span<const float> f) { append(f.data(), f.size() * sizeof(float)); }
  // Out of line: GCC 12 inlines vector growth here and then warns falsely (-Wstringop-overflow, PR 106199).
  [[gnu::noinline]] void append(const void* p, size_t n) {
    if (n == 0) return;
    const size_t o = bytes.size();
    bytes.resize(o + n);
    std::memcpy(bytes.data() + o, p, n);
  }
  std::vector<uint8_t> bytes;
};

class Reader {
 public:
  Reader(std::span<const uint8_t> b, std::string what) : bytes_(b), what_(std::move(what)) {}
  template <typename T>
  T get(const char* field) {
    need(sizeof(T), field);
    T v;
    std::memcpy(&v, bytes_.data() + pos_, sizeof(T));
    pos_ += sizeof(T);
    return v;
  }
  std::span<const uint8_t> get_bytes(size_t n, const char* field) {
    need(n, field);
    auto s = bytes_.subspan(pos_, n);
    pos_ += n;
    return s;
  }
  void get_floats(std::span<float> out, const char* field) {
    if (out.empty()) return;  // memcpy must not see the null pointer of an empty vector
    need(out.size() * sizeof(float), field);
    std::memcpy(out.data(), bytes_.data() + pos_, out.size() * sizeof(float));
    pos_ += out.size() * sizeof(float);
  }
  size_t remaining() const { return bytes_.size() - pos_; }
  [[noreturn]] void fail(const std::string& why) const { throw Error(what_ + ": " + why); }

 private:
  void need(size_t n, const char* field) const {
    if (n > remaining()) {
      std::ostringstream msg;
      msg << "truncated at byte " << pos_ << " reading " << field << " (" << n << " bytes needed, "
          << remaining() << " left)";
      fail(msg.str());
    }
  }
  std::span<const uint8_t> bytes_;
  size_t pos_ = 0;
  std::string what_;
};

std::vector<uint8_t> wrap(const char* magic, uint32_t version, const std::vector<uint8_t>& body) {
  Writer w;
  w.put_bytes({reinterpret_cast<const uint8_t*>(magic), 4});
  w.put(version);
  w.put(static_cast<uint64_t>(body.size()));
  w.put(crc32c(body));
  w.put_bytes(body);
  return w.bytes;
}

// The body, after checking magic, length and checksum; `version` in: the newest version this build reads,
// out: the file's (versions min_version..version are read).
std::span<const uint8_t> unwrap(std::span<const uint8_t> bytes, const char* magic, uint32_t& version,
                                const std::string& what, uint32_t min_version) {
  Reader r(bytes, what);
  const auto m = r.get_bytes(4, "magic");
  if (std::memcmp(m.data(), magic, 4) != 0) r.fail("bad magic (not a " + std::string(magic, 4) + " file)");
  const auto v = r.get<uint32_t>("format version");
  if (v < min_version || v > version)
    r.fail("unsupported format version " + std::to_string(v) + " (this build reads " +
           std::to_string(min_version) + " to " + std::to_string(version) + ")");
  version = v;
  const auto len = r.get<uint64_t>("body length");
  const auto crc = r.get<uint32_t>("checksum");
  if (len != r.remaining()) {
    std::ostringstream msg;
    msg << "body length " << len << " does not match the " << r.remaining() << " bytes present (truncated?)";
    r.fail(msg.str());
  }
  const auto body = bytes.subspan(kHeaderSize);
  if (crc32c(body) != crc) r.fail("CRC32C mismatch: the data is corrupt");
  return body;
}

void put_varint(std::vector<uint8_t>& out, uint64_t v) {
  while (v >= 0x80) {
    out.push_back(static_cast<uint8_t>(v | 0x80));
    v >>= 7;
  }
  out.push_back(static_cast<uint8_t>(v));
}

}  // namespace

std::vector<uint8_t> encode_map(const BakedMap& map) {
  const ModelConfig& c = map.config();
  const int L = c.feature_levels;
  if (map.octree().levels() != L) throw Error("encode_map: the map is empty (not baked)");
  Writer w;
  put_model_config(w, c);
  // Octree: sorted finest-level keys, delta-coded as varints, then zstd. Coarser levels are their parents.
  std::vector<uint64_t> keys = map.octree().voxel_keys(L - 1);
  std::sort(keys.begin(), keys.end());
  std::vector<uint8_t> deltas;
  uint64_t prev = 0;
  for (uint64_t k : keys) {
    put_varint(deltas, k - prev);
    prev = k;
  }
  std::vector<uint8_t> packed(ZSTD_compressBound(deltas.size()));
  const size_t zn = ZSTD_compress(packed.data(), packed.size(), deltas.data(), deltas.size(), 19);
  if (ZSTD_isError(zn)) throw Error(std::string("encode_map: zstd: ") + ZSTD_getErrorName(zn));
  w.put(static_cast<uint64_t>(keys.size()));
  w.put(static_cast<uint64_t>(zn));
  w.put_bytes({packed.data(), zn});
  w.put_floats(map.decoder());
  for (int l = 0; l < L; ++l) {
    w.put_floats(map.offsets(l));
    w.put_floats(map.bias(l));
    w.put_bytes(map.packed_codes(l));
    w.put_floats(map.features(l));
  }
  if (c.half_continuous) {
    std::vector<uint16_t> halves(map.continuous().size());
    std::transform(map.continuous().begin(), map.continuous().end(), halves.begin(), float_to_half);
    w.append(halves.data(), halves.size() * sizeof(uint16_t));
  } else {
    w.put_floats(map.continuous());
  }
  return wrap(kMapMagic, kMapVersion, w.bytes);
}

BakedMap decode_map(std::span<const uint8_t> bytes, const MapLimits& limits) {
  const std::string what = "map data";
  uint32_t version = kMapVersion;
  Reader r(unwrap(bytes, kMapMagic, version, what, 1), what);
  BakedMap out;
  out.config_ = get_model_config(r, version == 1   ? ModelConfigForm::kNoHalfFlag
                                    : version == 2 ? ModelConfigForm::kNoInterpolation
                                                   : ModelConfigForm::kCurrent);
  const ModelConfig& c = out.config_;
  const auto count = r.get<uint64_t>("leaf count");
  const auto zn = r.get<uint64_t>("octree length");
  const auto z = r.get_bytes(zn, "octree");
  // Bounded before anything is allocated for the leaves: by the hard cap, and by the rows they need, which
  // must follow in the body (every leaf brings at least one corner row at the finest level).
  if (count > limits.max_leaves)
    r.fail("leaf count " + std::to_string(count) + " exceeds the limit of " + std::to_string(limits.max_leaves));
  if (const uint64_t need = bounded::dnm_rows_bytes_at_least(c, count); need > r.remaining())
    r.fail("leaf count " + std::to_string(count) + " needs at least " + std::to_string(need) +
           " bytes of rows, the body holds " + std::to_string(r.remaining()));
  // A varint holds at most 64 bits in 10 bytes: the decompressed block is bounded by the count.
  const unsigned long long raw_size = ZSTD_getFrameContentSize(z.data(), z.size());
  if (raw_size == ZSTD_CONTENTSIZE_ERROR || raw_size == ZSTD_CONTENTSIZE_UNKNOWN || raw_size < count ||
      raw_size > count * kMaxVarintBytes)
    r.fail("corrupt octree block");
  // Keys are read through a fixed buffer and the octree is built a chunk at a time, each chunk checked
  // against the row cap and the rows the body holds: scattered leaves (eight corners each at every level)
  // cannot make the octree outgrow the input, and nothing proportional to the claimed count is allocated
  // before the leaves are built.
  out.tree_ = FeatureOctree(c.leaf_size, c.feature_levels, c.interpolation);
  const size_t rows_bytes = r.remaining();
  auto check = [&](const FeatureOctree& tree) {
    if (const uint64_t rows = bounded::total_corners(tree); rows > limits.max_rows)
      r.fail(std::to_string(rows) + " corner rows exceed the limit of " + std::to_string(limits.max_rows));
    if (const uint64_t need = bounded::dnm_rows_bytes(c, tree); need > rows_bytes)
      r.fail("the octree needs at least " + std::to_string(need) + " bytes of rows, the body holds " +
             std::to_string(rows_bytes));
  };
  try {
    bounded::Inflater inflater;
    bounded::VarintFrame varints(inflater, z, raw_size);
    std::vector<Vec3i> chunk;
    chunk.reserve(bounded::kChunk);
    uint64_t key = 0;
    for (uint64_t i = 0; i < count; ++i) {
      const uint64_t v = varints.next();
      if (i > 0 && v == 0) r.fail("repeated leaf key");
      if (v >= (uint64_t{1} << (3 * kMortonBits)) - key) r.fail("leaf key out of range");
      key += v;
      chunk.push_back(morton_decode(key));
      if (chunk.size() == bounded::kChunk || i + 1 == count) {
        out.tree_.allocate_leaves(chunk);
        check(out.tree_);
        chunk.clear();
      }
    }
    varints.finish();
    check(out.tree_);
  } catch (const Error& e) {
    if (std::string(e.what()).rfind(what, 0) == 0) throw;
    r.fail(std::string("octree block: ") + e.what());
  }
  out.resize_for_tree();
  r.get_floats(out.decoder_, "decoder");
  for (int l = 0; l < c.feature_levels; ++l) {
    r.get_floats(out.offsets_[l], "offsets");
    r.get_floats(out.bias_[l], "bias");
    const auto codes = r.get_bytes(out.codes_[l].size(), "codes");
    std::copy(codes.begin(), codes.end(), out.codes_[l].begin());
    r.get_floats(out.features_[l], "features");
  }
  if (c.half_continuous) {
    const auto halves = r.get_bytes(out.continuous_.size() * sizeof(uint16_t), "continuous");
    for (size_t i = 0; i < out.continuous_.size(); ++i)
      out.continuous_[i] = half_to_float(static_cast<uint16_t>(halves[2 * i] | halves[2 * i + 1] << 8));
  } else {
    r.get_floats(out.continuous_, "continuous");
  }
  if (r.remaining() != 0) r.fail(std::to_string(r.remaining()) + " trailing bytes");
  out.derive();  // B-bit vq indices always address the 2^B-row codebook: nothing else to check
  return out;
}

namespace {
// Write, fsync, rename, fsync the folder: after a power cut the path holds the old file or the whole
// new one (a rename without the first fsync can leave a named but empty or partial file behind).
void write_file(const std::filesystem::path& path, const std::vector<uint8_t>& bytes) {
  const std::filesystem::path tmp = path.string() + ".tmp";
  const auto fail = [&](const std::string& what) {
    const std::string why = std::strerror(errno);
    throw Error(what + " " + path.string() + ": " + why);
  };
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) fail("cannot write");
  size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      const int e = errno;
      ::close(fd);
      errno = e;
      fail("write failed:");
    }
    done += static_cast<size_t>(n);
  }
  if (::fsync(fd) != 0) {
    const int e = errno;
    ::close(fd);
    errno = e;
    fail("fsync failed:");
  }
  if (::close(fd) != 0) fail("close failed:");
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);  // readers never see a half-written file
  if (ec) throw Error("cannot rename " + tmp.string() + " to " + path.string() + ": " + ec.message());
  const std::filesystem::path parent = path.has_parent_path() ? path.parent_path() : std::filesystem::path(".");
  const int dir = ::open(parent.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dir < 0) fail("cannot open the folder of");
  const int rc = ::fsync(dir);  // the rename itself is durable
  ::close(dir);
  if (rc != 0) fail("fsync of the folder failed for");
}

std::vector<uint8_t> read_file(const std::filesystem::path& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw Error("cannot open " + path.string());
  return std::vector<uint8_t>(std::istreambuf_iterator<char>(f), {});
}
}  // namespace

void save_map(const std::filesystem::path& path, const BakedMap& map) {
  write_file(path, encode_map(map));
}

BakedMap load_map(const std::filesystem::path& path) {
  const auto bytes = read_file(path);
  try {
    return decode_map(bytes);
  } catch (const Error& e) {
    throw Error(path.string() + ": " + e.what());
  }
}

StorageBreakdown storage(const BakedMap& map) {
  const ModelConfig& c = map.config();
  StorageBreakdown s;
  for (int l = 0; l < c.feature_levels; ++l) {
    s.code_bytes += map.packed_codes(l).size();
    s.component_bytes += (map.offsets(l).size() + map.bias(l).size()) * sizeof(float);
    s.feature_bytes += map.features(l).size() * sizeof(float);
    s.voxels += map.octree().num_voxels(l);
    s.corners += map.octree().num_corners(l);
  }
  s.continuous_bytes = map.continuous().size() * sizeof(float);
  s.rep_bytes = s.code_bytes + s.component_bytes + s.continuous_bytes + s.feature_bytes;
  s.octree_bytes = 8 * s.voxels;
  s.total_bytes = s.rep_bytes + s.octree_bytes;
  s.decoder_bytes = map.decoder().size() * sizeof(float);
  s.own_bytes = encode_map(map).size();
  s.own_code_bytes = s.code_bytes;
  s.own_continuous_bytes = map.continuous().size() * (c.half_continuous ? sizeof(uint16_t) : sizeof(float));
  s.own_feature_bytes = s.feature_bytes;
  s.own_model_bytes = s.component_bytes + s.decoder_bytes;
  s.own_octree_bytes =
      s.own_bytes - s.own_code_bytes - s.own_continuous_bytes - s.own_feature_bytes - s.own_model_bytes;
  return s;
}

std::vector<uint8_t> SharedModel::encode() const {
  Writer w;
  w.put(static_cast<uint8_t>(mode));
  w.put(static_cast<uint8_t>(feature_levels));
  w.put(static_cast<uint8_t>(feature_dim));
  w.put(static_cast<uint8_t>(bits));
  w.put(static_cast<uint16_t>(hidden_dim));
  w.put(static_cast<uint8_t>(interpolation));
  w.put(static_cast<uint32_t>(decoder.size()));
  w.put_floats(decoder);
  w.put(static_cast<uint32_t>(components.size()));
  for (const auto& comp : components) {
    w.put(static_cast<uint32_t>(comp.size()));
    w.put_floats(comp);
  }
  return wrap(kSharedMagic, kSharedVersion, w.bytes);
}

SharedModel SharedModel::decode(std::span<const uint8_t> bytes) {
  const std::string what = "shared model";
  uint32_t version = kSharedVersion;
  Reader r(unwrap(bytes, kSharedMagic, version, what, 1), what);
  SharedModel s;
  const auto mode = r.get<uint8_t>("mode");
  if (mode > static_cast<uint8_t>(FeatureMode::kDecompositionNaive)) r.fail("unknown feature mode");
  s.mode = static_cast<FeatureMode>(mode);
  s.feature_levels = r.get<uint8_t>("feature_levels");
  s.feature_dim = r.get<uint8_t>("feature_dim");
  s.bits = r.get<uint8_t>("bits");
  s.hidden_dim = r.get<uint16_t>("hidden_dim");
  s.interpolation = Interpolation::kSmoothstep;  // version 1
  if (version >= 2) {
    const auto interp = r.get<uint8_t>("interpolation");
    if (interp > static_cast<uint8_t>(Interpolation::kTrilinear)) r.fail("unknown interpolation");
    s.interpolation = static_cast<Interpolation>(interp);
  }
  ModelConfig c;
  c.mode = s.mode;
  c.feature_levels = s.feature_levels;
  c.feature_dim = s.feature_dim;
  c.bits = s.bits;
  c.hidden_dim = s.hidden_dim;
  try {
    c.validate();
  } catch (const Error& e) {
    r.fail(e.what());
  }
  const auto nd = r.get<uint32_t>("decoder size");
  if (nd != static_cast<uint32_t>(c.decoder_size())) r.fail("decoder size does not match its dimensions");
  if (static_cast<uint64_t>(nd) * sizeof(float) > r.remaining()) r.fail("truncated decoder");
  s.decoder.resize(nd);
  r.get_floats(s.decoder, "decoder");
  const auto nl = r.get<uint32_t>("level count");
  if (nl != static_cast<uint32_t>(s.feature_levels)) r.fail("component set count does not match the levels");
  s.components.resize(nl);
  for (auto& comp : s.components) {
    const auto n = r.get<uint32_t>("component size");
    if (n != static_cast<uint32_t>(c.component_size()))
      r.fail("component set size does not match its dimensions");
    if (static_cast<uint64_t>(n) * sizeof(float) > r.remaining()) r.fail("truncated component set");
    comp.resize(n);
    r.get_floats(comp, "components");
  }
  if (r.remaining() != 0) r.fail("trailing bytes");
  return s;
}

void save_shared_model(const std::filesystem::path& path, const SharedModel& shared) {
  write_file(path, shared.encode());
}

SharedModel load_shared_model(const std::filesystem::path& path) {
  const auto bytes = read_file(path);
  try {
    return SharedModel::decode(bytes);
  } catch (const Error& e) {
    throw Error(path.string() + ": " + e.what());
  }
}

}  // namespace dnmap
