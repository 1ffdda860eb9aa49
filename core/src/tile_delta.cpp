// The map delta body (docs/protocol.md, "Map delta body"): encoder and decoder side by side.
//
// "DNMD" | u16 format version | u16 flags (0) | u64 base version | config (25 bytes, as in .dnm version 3)
// | u64 new leaf count | u64 compressed length | zstd(varint gaps of the sorted new finest-level keys)
// | row groups: one per level (codes, or shine features), then the continuous rows (dnmap)
// row group: u64 rows | u64 compressed length | zstd(varint gaps of the sorted row indices)
//            | u8 element kind | u8 row width | values of the listed rows in list order
//            (a delta's codes and binary16 rows: u64 length | zstd(residuals against the base))
#include "dnmap/tile_delta.hpp"

#include <zstd.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstring>
#include <memory>
#include <sstream>
#include <string>

#include "bounded_decode.hpp"
#include "dnmap/half.hpp"
#include "dnmap/morton.hpp"
#include "model_config_codec.hpp"

namespace dnmap {

static_assert(std::endian::native == std::endian::little, "the formats are written in host order");

namespace {

constexpr size_t kFixedHeader = 4 + 2 + 2 + 8;
constexpr uint64_t kMaxVarintBytes = 10;  // LEB128 of a 64-bit value: bounds a list's decompressed size
constexpr int kZstdLevel = 9;  // on the update path: most of the ratio of 19 at a fraction of its time
// Element kinds of a row group; the width is elements per row. Kind 1 is what the base map stores today;
// another storage precision gets its own kind, so a delta always carries rows as the map holds them.
constexpr uint8_t kPackedCodes = 0;  // width bits per row, LSB first, rows packed back to back
constexpr uint8_t kFloat32 = 1;      // width little-endian IEEE floats per row
constexpr uint8_t kFloat16 = 2;      // width little-endian IEEE binary16 values per row (half_continuous)
// Rows as residuals against the base's, in one zstd frame: a few hundred training steps flip a few bits of a
// code and move a value by some units in its last place, so the residuals are mostly zero bits and small
// numbers, where the values themselves are not. A new corner's base is its initial code (format 4; format
// 3: all zero bits) and +0.0.
constexpr uint8_t kCodesXor = 3;   // kind 0's packing of code XOR base code
constexpr uint8_t kFloat16Diff = 4;  // zigzag(ordinal(value) - ordinal(base)) per binary16: low bytes, then high
constexpr uint16_t kFirstResidualVersion = 3;
// 4: snapshots take the residual kinds too, and a new corner's code residual is against its initial code
// (initial_code, dnmap/model_config.hpp), which a corner that has not trained yet still holds.
constexpr uint16_t kFirstInitialCodeVersion = 4;

// A small signed difference (mod 2^16) as a small unsigned number: 0, -1, 1, -2, ... -> 0, 1, 2, 3, ...
inline uint16_t zigzag16(uint16_t r) {
  return static_cast<uint16_t>((r << 1) ^ static_cast<uint16_t>(-static_cast<int>(r >> 15)));
}
inline uint16_t unzigzag16(uint16_t z) { return static_cast<uint16_t>((z >> 1) ^ static_cast<uint16_t>(-(z & 1))); }

class Out {
 public:
  template <typename T>
  void put(T v) {
    append(&v, sizeof(T));
  }
  [[gnu::noinline]] void append(const void* p, size_t n) {
    if (n == 0) return;
    const size_t o = bytes.size();
    bytes.resize(o + n);
    std::memcpy(bytes.data() + o, p, n);
  }
  std::vector<uint8_t> bytes;
};

class In {
 public:
  explicit In(std::span<const uint8_t> b) : bytes_(b) {}
  template <typename T>
  T get(const char* field) {
    T v;
    std::memcpy(&v, take(sizeof(T), field).data(), sizeof(T));
    return v;
  }
  std::span<const uint8_t> take(uint64_t n, const char* field) {
    if (n > bytes_.size() - pos_) {
      std::ostringstream msg;
      msg << "truncated at byte " << pos_ << " reading " << field << " (" << n << " bytes needed, "
          << bytes_.size() - pos_ << " left)";
      fail(msg.str());
    }
    auto s = bytes_.subspan(pos_, static_cast<size_t>(n));
    pos_ += static_cast<size_t>(n);
    return s;
  }
  size_t remaining() const { return bytes_.size() - pos_; }
  size_t size() const { return bytes_.size(); }
  [[noreturn]] static void fail(const std::string& why) { throw Error("map delta: " + why); }
  // One decompression context for the body's blocks, made for the first (a copy of the reader made after
  // that shares it).
  bounded::Inflater& inflater() {
    if (!inflater_) inflater_ = std::make_shared<bounded::Inflater>();
    return *inflater_;
  }

 private:
  std::span<const uint8_t> bytes_;
  size_t pos_ = 0;
  std::shared_ptr<bounded::Inflater> inflater_;
};

bool same_config(const ModelConfig& a, const ModelConfig& b) {
  return a.leaf_size == b.leaf_size && a.feature_levels == b.feature_levels && a.feature_dim == b.feature_dim &&
         a.bits == b.bits && a.mode == b.mode && a.hidden_dim == b.hidden_dim && a.sigma == b.sigma &&
         a.efficient == b.efficient && a.seed == b.seed && a.half_continuous == b.half_continuous &&
         a.interpolation == b.interpolation;
}

// A block (a list's varints, a group's residuals): u64 frame length, then one zstd frame holding `raw`
// (its content size recorded); an empty block is length 0 and no frame.
void put_frame(Out& w, const std::vector<uint8_t>& raw) {
  if (raw.empty()) {
    w.put(uint64_t{0});
    return;
  }
  std::vector<uint8_t> z(ZSTD_compressBound(raw.size()));
  const size_t zn = ZSTD_compress(z.data(), z.size(), raw.data(), raw.size(), kZstdLevel);
  if (ZSTD_isError(zn)) throw Error(std::string("map delta: zstd: ") + ZSTD_getErrorName(zn));
  w.put(static_cast<uint64_t>(zn));
  w.append(z.data(), zn);
}

// Sorted distinct values as varint gaps (the first from 0), zstd-compressed: count, length, frame.
void put_sorted(Out& w, const std::vector<uint64_t>& values) {
  std::vector<uint8_t> raw;
  uint64_t prev = 0;
  for (uint64_t v : values) {
    uint64_t d = v - prev;
    prev = v;
    while (d >= 0x80) {
      raw.push_back(static_cast<uint8_t>(d | 0x80));
      d >>= 7;
    }
    raw.push_back(static_cast<uint8_t>(d));
  }
  w.put(static_cast<uint64_t>(values.size()));
  put_frame(w, raw);  // no values: no varints, length 0
}

// The inverse: exactly `size` bytes (the listed rows' residuals, so bounded by the rows the level holds),
// or a refusal; zstd's window is capped as for the lists.
std::vector<uint8_t> get_frame(In& r, uint64_t size, const char* what) {
  const auto zn = r.get<uint64_t>(what);
  const auto z = r.take(zn, what);
  if (size == 0) {
    if (zn != 0) In::fail(std::string("an empty ") + what + " block with data");
    return {};
  }
  const unsigned long long raw_size = ZSTD_getFrameContentSize(z.data(), z.size());
  if (raw_size != size) In::fail(std::string("corrupt ") + what + " block (not the " + std::to_string(size) + " bytes its rows need)");
  std::vector<uint8_t> raw(static_cast<size_t>(size));
  ZSTD_DCtx* ctx = nullptr;
  try {
    ctx = r.inflater().fresh();
  } catch (const Error& e) {
    In::fail(e.what());
  }
  const size_t n = ZSTD_decompressDCtx(ctx, raw.data(), raw.size(), z.data(), z.size());
  if (ZSTD_isError(n) || n != size) In::fail(std::string("corrupt ") + what + " block");
  return raw;
}

// The inverse, refusing a count above `max_count`, repeated or unsorted values and values >= `limit`.
// Allocation is bounded by max_count (which the caller bounds by what the input can hold).
std::vector<uint64_t> get_sorted(In& r, uint64_t max_count, uint64_t limit, const char* what) {
  const auto count = r.get<uint64_t>(what);
  const auto zn = r.get<uint64_t>(what);
  const auto z = r.take(zn, what);
  if (count > max_count) In::fail(std::string("implausible ") + what + " count " + std::to_string(count));
  if (count == 0) {
    if (zn != 0) In::fail(std::string("an empty ") + what + " list with data");
    return {};
  }
  const unsigned long long raw_size = ZSTD_getFrameContentSize(z.data(), z.size());
  if (raw_size == ZSTD_CONTENTSIZE_ERROR || raw_size == ZSTD_CONTENTSIZE_UNKNOWN || raw_size < count ||
      raw_size > count * kMaxVarintBytes)
    In::fail(std::string("corrupt ") + what + " block");
  std::vector<uint64_t> out;
  out.reserve(count);
  try {
    bounded::VarintFrame varints(r.inflater(), z, raw_size);
    uint64_t value = 0;
    for (uint64_t i = 0; i < count; ++i) {
      const uint64_t d = varints.next();
      if (i > 0 && d == 0) In::fail(std::string("repeated ") + what);
      if (d >= limit - value) In::fail(std::string(what) + " out of range");
      value += d;
      out.push_back(value);
    }
    varints.finish();
  } catch (const Error& e) {
    if (std::string(e.what()).rfind("map delta", 0) == 0) throw;
    In::fail(std::string(what) + " block: " + e.what());
  }
  return out;
}

// The shape of a delta body read without decompressing or allocating anything: every list's count, each
// group's kind, width and values present. The decoder bounds the octree by it before building it.
struct DeltaShape {
  uint64_t new_leaves = 0;
  std::vector<uint64_t> rows;  // listed rows per level
};

uint64_t scan_list(In& r, const char* what) {
  const auto count = r.get<uint64_t>(what);
  const auto zn = r.get<uint64_t>(what);
  r.take(zn, what);
  if (count == 0 && zn != 0) In::fail(std::string("an empty ") + what + " list with data");
  if (count > 0 && zn == 0) In::fail(std::string("a ") + what + " list of " + std::to_string(count) + " without data");
  return count;
}

// The element kinds of a body: a delta of format 3, and any body of format 4 or later, codes its codes and
// binary16 rows as residuals; from format 4 a new corner's code is coded against its initial code.
struct Kinds {
  uint8_t codes = kPackedCodes, half = kFloat16;
  bool initial_codes = false;
};
Kinds kinds_for(uint16_t version, bool delta) {
  if (version >= kFirstInitialCodeVersion) return {kCodesXor, kFloat16Diff, true};
  if (delta && version >= kFirstResidualVersion) return {kCodesXor, kFloat16Diff, false};
  return {};
}
// The code a row's residual is against: the base's where it has the corner, else (kinds.initial_codes) the
// corner's initial code.
uint32_t code_base(const Kinds& kinds, const ModelConfig& c, const BakedMap* base, const FeatureOctree& tree,
                   int l, uint32_t from, size_t row) {
  if (from != FlatHashMap::kMissing) return base->code(l, from);
  return kinds.initial_codes ? initial_code(c, l, tree.corner_keys(l)[row]) : 0u;
}

DeltaShape scan_delta(In r, const ModelConfig& c, const Kinds& kinds) {
  DeltaShape shape;
  shape.new_leaves = scan_list(r, "leaf key");
  auto group = [&](uint8_t kind, int width, uint64_t bits_per_row, const char* what) {
    const uint64_t rows = scan_list(r, what);
    if (r.get<uint8_t>("element kind") != kind || r.get<uint8_t>("row width") != width)
      In::fail("a row group of another element kind or width than the map stores");
    if (kind == kCodesXor || kind == kFloat16Diff)
      r.take(r.get<uint64_t>(what), what);  // one frame; its content size is checked when it is read
    else
      r.take(bounded::add(bounded::mul(rows, bits_per_row), 7) / 8, what);
    return rows;
  };
  const uint64_t D = static_cast<uint64_t>(c.feature_dim);
  for (int l = 0; l < c.feature_levels; ++l)
    shape.rows.push_back(c.has_codes() ? group(kinds.codes, c.bits, static_cast<uint64_t>(c.bits), "row index")
                                       : group(kFloat32, c.feature_dim, D * 32, "row index"));
  if (c.has_continuous())
    group(c.half_continuous ? kinds.half : kFloat32, c.feature_dim, D * (c.half_continuous ? 16 : 32),
          "continuous row index");
  if (r.remaining() != 0) In::fail(std::to_string(r.remaining()) + " trailing bytes");
  return shape;
}

uint32_t get_bits(std::span<const uint8_t> packed, uint64_t bit0, int bits) {
  uint32_t c = 0;
  for (int j = 0; j < bits; ++j) {
    const uint64_t b = bit0 + j;
    c |= static_cast<uint32_t>((packed[b >> 3] >> (b & 7)) & 1u) << j;
  }
  return c;
}

void set_bits(std::span<uint8_t> packed, uint64_t bit0, int bits, uint32_t code) {
  for (int j = 0; j < bits; ++j) {
    const uint64_t b = bit0 + j;
    const uint8_t m = static_cast<uint8_t>(1u << (b & 7));
    if ((code >> j) & 1u)
      packed[b >> 3] |= m;
    else
      packed[b >> 3] &= static_cast<uint8_t>(~m);
  }
}

// One level's rows of `next` mapped to the rows of `base` holding the same corner (kMissing: a new corner).
std::vector<uint32_t> base_rows(const FeatureOctree* base, const FeatureOctree& next, int level) {
  const auto& keys = next.corner_keys(level);
  std::vector<uint32_t> rows(keys.size(), FlatHashMap::kMissing);
  if (base)
    for (size_t r = 0; r < keys.size(); ++r) rows[r] = base->find_corner(level, morton_decode(keys[r]));
  return rows;
}

bool same_floats(std::span<const float> a, size_t ra, std::span<const float> b, size_t rb, int width) {
  return std::memcmp(a.data() + ra * width, b.data() + rb * width, sizeof(float) * width) == 0;
}

// Puts back the rows of `rows` (width D) whose every component is within `tol` of the base row.
void settle_rows(std::vector<float>& rows, std::span<const float> base, const std::vector<uint32_t>& from, int D,
                 float tol) {
  for (size_t r = 0; r < from.size(); ++r) {
    if (from[r] == FlatHashMap::kMissing) continue;
    float* row = rows.data() + r * D;
    const float* old = base.data() + static_cast<size_t>(from[r]) * D;
    bool near = true;
    for (int d = 0; d < D && near; ++d) near = std::abs(row[d] - old[d]) <= tol;
    if (near) std::copy(old, old + D, row);
  }
}

}  // namespace

BakedMap settle_onto(const BakedMap& published, const BakedMap& next, float tolerance) {
  const ModelConfig& c = next.config();
  if (!(tolerance > 0.0f) || !same_config(published.config(), c) || next.octree().levels() != c.feature_levels)
    return next;
  const int L = c.feature_levels, D = c.feature_dim;
  if (next.octree().num_voxels(L - 1) < published.octree().num_voxels(L - 1)) return next;
  BakedMap out = next;
  if (c.mode == FeatureMode::kShine)
    for (int l = 0; l < L; ++l)
      settle_rows(out.features_[l], published.features(l), base_rows(&published.octree(), out.octree(), l), D,
                  tolerance);
  if (c.has_continuous())
    settle_rows(out.continuous_, published.continuous(), base_rows(&published.octree(), out.octree(), 0), D,
                tolerance);
  out.derive();
  return out;
}

uint16_t round_half_mantissa(uint16_t h, int mantissa_bits) {
  const int drop = 10 - std::clamp(mantissa_bits, 0, 10);
  const uint16_t magnitude = h & 0x7fff;
  if (drop == 0 || magnitude >= 0x7c00) return h;
  const uint32_t half = 1u << (drop - 1), odd = (magnitude >> drop) & 1u;
  // A carry out of the mantissa steps the exponent, which is the right rounding there too.
  const uint32_t rounded = ((magnitude + half - 1 + odd) >> drop) << drop;
  if (rounded >= 0x7c00) return h;
  return static_cast<uint16_t>((h & 0x8000) | rounded);
}

BakedMap coarsen_rows(const BakedMap* published, const BakedMap& next, int mantissa_bits, float tolerance) {
  const ModelConfig& c = next.config();
  if ((mantissa_bits >= 10 && !(tolerance > 0.0f)) || !c.has_continuous() || !c.half_continuous ||
      next.octree().levels() != c.feature_levels)
    return next;
  const bool base = published && same_config(published->config(), c) &&
                    published->octree().levels() == c.feature_levels;
  const std::vector<uint32_t> from = base_rows(base ? &published->octree() : nullptr, next.octree(), 0);
  const size_t D = static_cast<size_t>(c.feature_dim);
  BakedMap out = next;
  if (base && tolerance > 0.0f)
    settle_rows(out.continuous_, published->continuous(), from, static_cast<int>(D), tolerance);
  for (size_t r = 0; r < from.size(); ++r)
    for (size_t d = 0; d < D; ++d) {
      float& x = out.continuous_[r * D + d];
      const float q = half_to_float(round_half_mantissa(float_to_half(x), mantissa_bits));
      if (from[r] != FlatHashMap::kMissing) {
        const float p = published->continuous()[size_t{from[r]} * D + d];
        if (std::abs(x - p) <= std::abs(x - q)) {
          x = p;
          continue;
        }
      }
      x = q;
    }
  out.derive();
  return out;
}

std::vector<uint8_t> encode_map_delta(const BakedMap* base, uint64_t base_version, const BakedMap& next,
                                      uint16_t format_version) {
  const ModelConfig& c = next.config();
  const int L = c.feature_levels, D = c.feature_dim, B = c.bits;
  if (next.octree().levels() != L) throw Error("encode_map_delta: the map is empty (not baked)");
  if ((base == nullptr) != (base_version == 0))
    throw Error("encode_map_delta: a base map needs a base version and a snapshot none");
  if (base && !same_config(base->config(), c)) throw Error("encode_map_delta: the base has another configuration");
  if (format_version < 2 || format_version > kMapDeltaVersion)
    throw Error("encode_map_delta: format version " + std::to_string(format_version) + " (2 to " +
                std::to_string(kMapDeltaVersion) + " are written)");
  const Kinds kinds = kinds_for(format_version, base != nullptr);
  Out w;
  w.put(kMapDeltaMagic);
  w.put(format_version);
  w.put(uint16_t{0});
  w.put(base_version);
  put_model_config(w, c);
  std::vector<uint64_t> leaves;
  for (uint64_t k : next.octree().voxel_keys(L - 1))
    if (!base || base->octree().find_voxel(L - 1, morton_decode(k)) == FlatHashMap::kMissing) leaves.push_back(k);
  if (base && next.octree().num_voxels(L - 1) != base->octree().num_voxels(L - 1) + leaves.size())
    throw Error("encode_map_delta: the base holds leaves the new map does not");
  std::sort(leaves.begin(), leaves.end());
  put_sorted(w, leaves);
  std::vector<uint32_t> level0;
  for (int l = 0; l < L; ++l) {
    const std::vector<uint32_t> from = base_rows(base ? &base->octree() : nullptr, next.octree(), l);
    std::vector<uint64_t> rows;
    for (size_t r = 0; r < from.size(); ++r) {
      const uint32_t b = from[r];
      const bool same = b != FlatHashMap::kMissing &&
                        (c.has_codes() ? base->code(l, b) == next.code(l, r)
                                       : same_floats(base->features(l), b, next.features(l), r, D));
      if (!same) rows.push_back(r);
    }
    put_sorted(w, rows);
    if (c.has_codes()) {
      w.put(kinds.codes);
      w.put(static_cast<uint8_t>(B));
      std::vector<uint8_t> packed((rows.size() * B + 7) / 8, 0);
      for (size_t i = 0; i < rows.size(); ++i) {
        uint32_t code = next.code(l, rows[i]);
        if (kinds.codes == kCodesXor) code ^= code_base(kinds, c, base, next.octree(), l, from[rows[i]], rows[i]);
        set_bits(packed, i * B, B, code);
      }
      if (kinds.codes == kCodesXor)
        put_frame(w, packed);
      else
        w.append(packed.data(), packed.size());
    } else {
      w.put(kFloat32);
      w.put(static_cast<uint8_t>(D));
      for (uint64_t r : rows) w.append(next.features(l).data() + r * D, sizeof(float) * D);
    }
    if (l == 0) level0 = from;
  }
  if (c.has_continuous()) {
    std::vector<uint64_t> rows;
    for (size_t r = 0; r < level0.size(); ++r)
      if (level0[r] == FlatHashMap::kMissing || !same_floats(base->continuous(), level0[r], next.continuous(), r, D))
        rows.push_back(r);
    put_sorted(w, rows);
    w.put(c.half_continuous ? kinds.half : kFloat32);
    w.put(static_cast<uint8_t>(D));
    if (c.half_continuous && kinds.half == kFloat16Diff) {
      // Residual ordinals, the low bytes of every value first, then the high bytes (mostly zero).
      const size_t n = rows.size() * static_cast<size_t>(D);
      std::vector<uint8_t> planes(2 * n);
      for (size_t i = 0; i < rows.size(); ++i) {
        const uint32_t b = level0[rows[i]];
        for (int d = 0; d < D; ++d) {
          const uint16_t h = float_to_half(next.continuous()[rows[i] * D + d]);  // exact: the baked values are halves
          const uint16_t h0 = b == FlatHashMap::kMissing ? 0 : float_to_half(base->continuous()[size_t{b} * D + d]);
          const uint16_t z = zigzag16(static_cast<uint16_t>(half_ordinal(h) - half_ordinal(h0)));
          const size_t k = i * static_cast<size_t>(D) + static_cast<size_t>(d);
          planes[k] = static_cast<uint8_t>(z & 0xff);
          planes[n + k] = static_cast<uint8_t>(z >> 8);
        }
      }
      put_frame(w, planes);
    } else {
      for (uint64_t r : rows) {
        const float* row = next.continuous().data() + r * D;
        if (!c.half_continuous) {
          w.append(row, sizeof(float) * D);
          continue;
        }
        for (int d = 0; d < D; ++d) w.put(float_to_half(row[d]));  // exact: the baked values are halves
      }
    }
  }
  return std::move(w.bytes);
}

namespace {

struct FixedHeader {
  uint16_t version;
  uint64_t base_version;
};

FixedHeader read_fixed_header(std::span<const uint8_t> body) {
  In r(body);
  if (r.get<uint32_t>("magic") != kMapDeltaMagic) In::fail("bad magic (not a DNMD body)");
  const auto version = r.get<uint16_t>("format version");
  if (version < 2 || version > kMapDeltaVersion)
    In::fail("unsupported format version " + std::to_string(version) + " (this build reads 2 to " +
             std::to_string(kMapDeltaVersion) + ")");
  if (r.get<uint16_t>("flags") != 0) In::fail("unknown flags");
  return {version, r.get<uint64_t>("base version")};
}

// The new map's octree: the base's leaves and the new ones the body lists. Bounded before anything is
// allocated: the structure first (every group's values present), then the new leaves by the cap and by
// the base's finest corners plus the finest rows listed (distinct leaves have distinct corners
// leaf + (0, 0, 0), each a base corner or a new one, which must be listed); every level's corners by the
// base's plus the rows listed there, checked while the octree is built, so scattered new leaves stop it early.
FeatureOctree read_delta_tree(In& r, const ModelConfig& c, const Kinds& kinds, const BakedMap* base,
                              const MapLimits& limits) {
  const int L = c.feature_levels;
  const DeltaShape shape = scan_delta(r, c, kinds);
  const uint64_t base_leaves = base ? base->octree().num_voxels(L - 1) : 0;
  if (bounded::add(shape.new_leaves, base_leaves) > limits.max_leaves)
    In::fail(std::to_string(shape.new_leaves) + " new leaves on " + std::to_string(base_leaves) +
             " exceed the limit of " + std::to_string(limits.max_leaves) + " leaves");
  const uint64_t base_finest = base ? base->octree().num_corners(L - 1) : 0;
  if (shape.new_leaves > bounded::add(base_finest, shape.rows[L - 1]))
    In::fail(std::to_string(shape.new_leaves) + " new leaves need more corners than the base's " +
             std::to_string(base_finest) + " and the " + std::to_string(shape.rows[L - 1]) + " finest rows listed");
  const std::vector<uint64_t> added =
      get_sorted(r, shape.new_leaves, uint64_t{1} << (3 * kMortonBits), "leaf key");
  std::vector<uint64_t> keys = base ? base->octree().voxel_keys(L - 1) : std::vector<uint64_t>{};
  keys.insert(keys.end(), added.begin(), added.end());
  std::sort(keys.begin(), keys.end());
  if (std::adjacent_find(keys.begin(), keys.end()) != keys.end()) In::fail("a new leaf the base already holds");
  std::vector<Vec3i> leaves(keys.size());
  std::transform(keys.begin(), keys.end(), leaves.begin(), morton_decode);
  FeatureOctree tree(c.leaf_size, L, c.interpolation);
  std::vector<uint64_t> corner_bound(static_cast<size_t>(L));
  for (int l = 0; l < L; ++l)
    corner_bound[l] = bounded::add(base ? base->octree().num_corners(l) : 0, shape.rows[l]);
  // The tables sized once for what the delta claims, not doubled while the leaves go in: a level has at
  // most the base's rows and those listed (checked below as the leaves go in), at most 8 corners a leaf,
  // and no more voxels than corners. The counts listed are claims (their rows are compressed), so the
  // levels share the limit, finest first: all of them together reserve no more rows than the check below
  // lets a delta build before it is refused. A level left short grows as the leaves go in.
  uint64_t budget = limits.max_rows;
  for (int l = L - 1; l >= 0; --l) {
    const uint64_t corners = std::min({corner_bound[l], bounded::mul(8, leaves.size()), budget});
    budget -= corners;
    tree.reserve(l, static_cast<size_t>(std::min<uint64_t>(leaves.size(), corners)), static_cast<size_t>(corners));
  }
  try {
    bounded::allocate_checked(tree, leaves, [&](const FeatureOctree& t) {
      if (const uint64_t rows = bounded::total_corners(t); rows > limits.max_rows)
        In::fail(std::to_string(rows) + " corner rows exceed the limit of " + std::to_string(limits.max_rows));
      for (int l = 0; l < L; ++l)
        if (t.num_corners(l) > corner_bound[l])
          In::fail("level " + std::to_string(l) + " has more new corners than the " + std::to_string(shape.rows[l]) +
                   " rows listed");
    });
  } catch (const Error& e) {
    if (std::string(e.what()).rfind("map delta", 0) == 0) throw;
    In::fail(e.what());
  }
  return tree;
}

void expect_group(In& r, uint8_t kind, int width) {
  if (r.get<uint8_t>("element kind") != kind || r.get<uint8_t>("row width") != width)
    In::fail("a row group of another element kind or width than the map stores");
}

// Every row with no base row (`from` kMissing) must be among those listed.
void check_new_rows_listed(const std::vector<uint32_t>& from, const std::vector<uint64_t>& rows) {
  size_t i = 0;
  for (size_t row = 0; row < from.size(); ++row) {
    const bool listed = i < rows.size() && rows[i] == row;
    if (listed) ++i;
    if (!listed && from[row] == FlatHashMap::kMissing) In::fail("a new corner row without its value");
  }
}

// One level's codes: the base's where a row has one, then the listed rows (XOR residuals against the
// base's code or the initial code, code_base, in the residual kinds).
void read_codes(In& r, const Kinds& kinds, const ModelConfig& c, const BakedMap* base, const FeatureOctree& tree,
                int l, const std::vector<uint32_t>& from, const std::vector<uint64_t>& rows, std::span<uint8_t> dst) {
  const int B = c.bits;
  expect_group(r, kinds.codes, B);
  const uint64_t packed_size = (rows.size() * B + 7) / 8;
  std::vector<uint8_t> residuals;
  const std::span<const uint8_t> packed = kinds.codes == kCodesXor
                                              ? std::span<const uint8_t>(residuals = get_frame(r, packed_size, "codes"))
                                              : r.take(packed_size, "codes");
  for (size_t row = 0; row < from.size(); ++row)
    if (from[row] != FlatHashMap::kMissing) set_bits(dst, row * B, B, base->code(l, from[row]));
  for (size_t i = 0; i < rows.size(); ++i) {
    uint32_t code = get_bits(packed, i * B, B);
    if (kinds.codes == kCodesXor) code ^= code_base(kinds, c, base, tree, l, from[rows[i]], rows[i]);
    set_bits(dst, rows[i] * B, B, code);
  }
}

// One level's float features (shine): the base's rows, then the listed ones.
void read_features(In& r, const BakedMap* base, int l, int D, const std::vector<uint32_t>& from,
                   const std::vector<uint64_t>& rows, float* dst) {
  expect_group(r, kFloat32, D);
  const auto values = r.take(rows.size() * D * sizeof(float), "features");
  for (size_t row = 0; row < from.size(); ++row)
    if (from[row] != FlatHashMap::kMissing)
      std::memcpy(dst + row * D, base->features(l).data() + from[row] * D, sizeof(float) * D);
  for (size_t i = 0; i < rows.size(); ++i)
    std::memcpy(dst + rows[i] * D, values.data() + i * D * sizeof(float), sizeof(float) * D);
}

// The continuous rows of level 0 (`level0`: each row's base row): the base's, then the listed ones as
// float32, binary16, or binary16 ordinal residuals against the base's. Returns how many were listed.
uint64_t read_continuous(In& r, const ModelConfig& c, const Kinds& kinds, const BakedMap* base,
                         const std::vector<uint32_t>& level0, float* dst) {
  const int D = c.feature_dim;
  const std::vector<uint64_t> rows = get_sorted(r, level0.size(), level0.size(), "continuous row index");
  check_new_rows_listed(level0, rows);
  const size_t element = c.half_continuous ? sizeof(uint16_t) : sizeof(float);
  const uint8_t kind = c.half_continuous ? kinds.half : kFloat32;
  expect_group(r, kind, D);
  std::vector<uint8_t> residuals;
  const auto values = kind == kFloat16Diff ? std::span<const uint8_t>(residuals = get_frame(r, rows.size() * D * element, "continuous rows"))
                                           : r.take(rows.size() * D * element, "continuous rows");
  for (size_t row = 0; row < level0.size(); ++row)
    if (level0[row] != FlatHashMap::kMissing)
      std::memcpy(dst + row * D, base->continuous().data() + level0[row] * D, sizeof(float) * D);
  const size_t n = rows.size() * static_cast<size_t>(D);
  for (size_t i = 0; i < rows.size(); ++i) {
    if (kind == kFloat16Diff) {
      const uint32_t b = level0[rows[i]];
      for (int d = 0; d < D; ++d) {
        const size_t k = i * static_cast<size_t>(D) + static_cast<size_t>(d);
        const uint16_t z = static_cast<uint16_t>(values[k] | values[n + k] << 8);
        const uint16_t h0 = b == FlatHashMap::kMissing ? 0 : float_to_half(base->continuous()[size_t{b} * D + d]);
        const uint16_t h = half_from_ordinal(static_cast<uint16_t>(half_ordinal(h0) + unzigzag16(z)));
        dst[rows[i] * D + d] = half_to_float(h);
      }
      continue;
    }
    if (!c.half_continuous) {
      std::memcpy(dst + rows[i] * D, values.data() + i * D * sizeof(float), sizeof(float) * D);
      continue;
    }
    for (int d = 0; d < D; ++d) {
      const size_t at = (i * D + static_cast<size_t>(d)) * 2;
      dst[rows[i] * D + d] = half_to_float(static_cast<uint16_t>(values[at] | values[at + 1] << 8));
    }
  }
  return rows.size();
}

}  // namespace

uint64_t map_delta_base(std::span<const uint8_t> body) { return read_fixed_header(body).base_version; }

BakedMap apply_map_delta(const BakedMap* base, std::span<const uint8_t> body, const SharedModel& shared,
                         MapDeltaSummary* summary, const MapLimits& limits) {
  const FixedHeader fixed = read_fixed_header(body);
  const uint64_t base_version = fixed.base_version;
  const Kinds kinds = kinds_for(fixed.version, base_version != 0);
  In r(body.subspan(std::min(body.size(), kFixedHeader)));
  if (base_version == 0 && base) In::fail("a snapshot applied to a base");
  if (base_version != 0 && !base) In::fail("a delta against v" + std::to_string(base_version) + " without its base");
  BakedMap out;
  out.config_ = get_model_config(r, ModelConfigForm::kCurrent);
  const ModelConfig& c = out.config_;
  const int L = c.feature_levels, D = c.feature_dim;
  if (base && !same_config(base->config(), c)) In::fail("the delta's configuration differs from its base's");
  try {
    check_shared_model(shared, c);  // before anything is allocated for the tree
  } catch (const Error& e) {
    In::fail(std::string("the named shared model does not fit: ") + e.what());
  }
  out.tree_ = read_delta_tree(r, c, kinds, base, limits);
  out.resize_for_tree();
  out.take_shared(shared);  // the decoder, offsets W1 - W0 and bias exactly as bake() derives them

  uint64_t changed = 0;
  std::vector<uint32_t> level0;
  for (int l = 0; l < L; ++l) {
    const std::vector<uint32_t> from = base_rows(base ? &base->octree() : nullptr, out.tree_, l);
    const std::vector<uint64_t> rows = get_sorted(r, from.size(), from.size(), "row index");
    check_new_rows_listed(from, rows);
    changed += rows.size();
    if (c.has_codes())
      read_codes(r, kinds, c, base, out.tree_, l, from, rows, out.codes_[l]);
    else
      read_features(r, base, l, D, from, rows, out.features_[l].data());
    if (l == 0) level0 = from;
  }
  if (c.has_continuous()) changed += read_continuous(r, c, kinds, base, level0, out.continuous_.data());
  if (r.remaining() != 0) In::fail(std::to_string(r.remaining()) + " trailing bytes");
  out.derive();
  const uint64_t base_leaves = base ? base->octree().num_voxels(L - 1) : 0;
  if (summary) *summary = {base_version, out.tree_.num_voxels(L - 1) - base_leaves, changed};
  return out;
}

}  // namespace dnmap
