#pragma once
// What the map decoders (decode_map, apply_map_delta) share to bound every allocation by what the input
// really holds: the bytes a map of a given shape needs, an overflow-safe multiply, and an octree build in
// chunks that checks a budget after each chunk (corner rows only grow as leaves are added, so a budget
// exceeded part way is exceeded at the end: the build stops early, with at most one chunk over).
#include <zstd.h>

#include <cstdint>
#include <limits>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "dnmap/feature_octree.hpp"
#include "dnmap/model_config.hpp"

namespace dnmap::bounded {

// a * b, or UINT64_MAX when it does not fit (a byte count that large is never present).
inline uint64_t mul(uint64_t a, uint64_t b) {
  if (a != 0 && b > std::numeric_limits<uint64_t>::max() / a) return std::numeric_limits<uint64_t>::max();
  return a * b;
}
inline uint64_t add(uint64_t a, uint64_t b) {
  return b > std::numeric_limits<uint64_t>::max() - a ? std::numeric_limits<uint64_t>::max() : a + b;
}

// Bytes of `rows` rows of one level's table as the formats store them: packed B-bit codes (every mode but
// shine) or D float32 features (shine).
inline uint64_t table_bytes(const ModelConfig& c, uint64_t rows) {
  if (c.has_codes()) return add(mul(rows, static_cast<uint64_t>(c.bits)), 7) / 8;
  return mul(rows, static_cast<uint64_t>(c.feature_dim) * 4);
}
// Bytes of `rows` continuous rows (level 0, mode dnmap): D binary16 or float32 values.
inline uint64_t continuous_bytes(const ModelConfig& c, uint64_t rows) {
  if (!c.has_continuous()) return 0;
  return mul(rows, static_cast<uint64_t>(c.feature_dim) * (c.half_continuous ? 2 : 4));
}

// A .dnm body's decoder and per-level offsets and bias (core/src/map_file.cpp): fixed by the configuration.
inline uint64_t dnm_fixed_bytes(const ModelConfig& c) {
  const uint64_t D = static_cast<uint64_t>(c.feature_dim), B = static_cast<uint64_t>(c.bits);
  uint64_t n = static_cast<uint64_t>(c.decoder_size()) * 4;
  for (int l = 0; l < c.feature_levels; ++l) {
    if (c.mode == FeatureMode::kVq)
      n = add(n, (uint64_t{1} << B) * D * 4);
    else if (c.has_codes())
      n = add(n, (D * B + D) * 4);
  }
  return n;
}

// A .dnm body's bytes after the octree block for a tree of this shape: the fixed parts, every level's
// table, the continuous rows.
inline uint64_t dnm_rows_bytes(const ModelConfig& c, const FeatureOctree& tree) {
  uint64_t n = dnm_fixed_bytes(c);
  for (int l = 0; l < c.feature_levels; ++l) n = add(n, table_bytes(c, tree.num_corners(l)));
  return add(n, continuous_bytes(c, tree.levels() > 0 ? tree.num_corners(0) : 0));
}

// The same for a tree of `leaves` leaves before it is built: at least one corner row per leaf at the finest
// level (the corners leaf + (0, 0, 0) of distinct leaves are distinct), and the fixed parts.
inline uint64_t dnm_rows_bytes_at_least(const ModelConfig& c, uint64_t leaves) {
  return add(dnm_fixed_bytes(c), table_bytes(c, leaves));
}

inline uint64_t total_corners(const FeatureOctree& tree) {
  uint64_t n = 0;
  for (int l = 0; l < tree.levels(); ++l) n += tree.num_corners(l);
  return n;
}

// Allocates `leaves` in `tree` kChunk at a time, calling `check(tree)` (which throws to stop) after each.
constexpr size_t kChunk = 512;
template <class Check>
void allocate_checked(FeatureOctree& tree, std::span<const Vec3i> leaves, Check&& check) {
  for (size_t i = 0; i < leaves.size(); i += kChunk) {
    tree.allocate_leaves(leaves.subspan(i, std::min(kChunk, leaves.size() - i)));
    check(tree);
  }
  if (leaves.empty()) check(tree);
}

// One zstd decompression context and read buffer for every block of one decode: making them costs more
// than decompressing a small tile's lists. zstd's window is capped (kMaxWindowLog), so a frame cannot
// make the context allocate more than the window whatever it claims.
class Inflater {
 public:
  static constexpr int kMaxWindowLog = 23;  // what zstd level 19 uses for large inputs
  static constexpr size_t kBuffer = 64 << 10;
  // The context, ready for a new frame (its window cap kept).
  ZSTD_DCtx* fresh() {
    if (!ctx_) {
      ctx_.reset(ZSTD_createDCtx());
      if (!ctx_ || ZSTD_isError(ZSTD_DCtx_setParameter(ctx_.get(), ZSTD_d_windowLogMax, kMaxWindowLog))) {
        ctx_.reset();
        throw Error("zstd: cannot make a decompression context");
      }
    } else if (ZSTD_isError(ZSTD_DCtx_reset(ctx_.get(), ZSTD_reset_session_only))) {
      throw Error("zstd: cannot reset the decompression context");
    }
    return ctx_.get();
  }
  std::vector<uint8_t>& buffer() {
    if (buffer_.empty()) buffer_.resize(kBuffer);
    return buffer_;
  }

 private:
  std::unique_ptr<ZSTD_DCtx, size_t (*)(ZSTD_DCtx*)> ctx_{nullptr, &ZSTD_freeDCtx};
  std::vector<uint8_t> buffer_;
};

// The LEB128 varints of one zstd frame read through the inflater's fixed buffer: the decompressed block
// is never held whole, so reading a list costs O(64 KiB + window) whatever its frame claims. Throws
// dnmap::Error (unprefixed) for a frame that is not exactly `content_size` bytes of complete varints.
// One frame at a time per inflater.
class VarintFrame {
 public:
  VarintFrame(Inflater& inflater, std::span<const uint8_t> frame, uint64_t content_size)
      : ctx_(inflater.fresh()), buffer_(inflater.buffer()), in_{frame.data(), frame.size(), 0}, left_(content_size) {}
  // The next value; throws when the frame ends first or a varint is longer than 64 bits.
  uint64_t next() {
    uint64_t v = 0;
    for (int shift = 0;; shift += 7) {
      if (shift > 63) throw Error("varint longer than 64 bits");
      const uint8_t b = byte();
      v |= static_cast<uint64_t>(b & 0x7f) << shift;
      if (!(b & 0x80)) return v;
    }
  }
  // Throws unless the frame ended exactly at the last value read and held content_size bytes.
  void finish() {
    if (pos_ != have_) throw Error("trailing bytes in the block");
    while (more())
      if (have_ != 0) throw Error("trailing bytes in the block");
    if (left_ != 0) throw Error("the block is shorter than its frame says");
    if (in_.pos != in_.size) throw Error("trailing bytes after the block's frame");
  }

 private:
  bool more() {
    if (ended_) return false;
    ZSTD_outBuffer out{buffer_.data(), static_cast<size_t>(std::min<uint64_t>(buffer_.size(), left_ + 1)), 0};
    const size_t r = ZSTD_decompressStream(ctx_, &out, &in_);
    if (ZSTD_isError(r)) throw Error(std::string("zstd: ") + ZSTD_getErrorName(r));
    if (out.pos > left_) throw Error("the block is longer than its frame says");
    left_ -= out.pos;
    pos_ = 0;
    have_ = out.pos;
    if (r == 0) ended_ = true;
    if (out.pos == 0 && !ended_ && in_.pos == in_.size) throw Error("the block is truncated");
    return true;
  }
  uint8_t byte() {
    while (pos_ == have_)
      if (!more()) throw Error("the block ends inside its values");
    return buffer_[pos_++];
  }
  ZSTD_DCtx* ctx_;
  std::vector<uint8_t>& buffer_;
  ZSTD_inBuffer in_;
  uint64_t left_;
  size_t pos_ = 0, have_ = 0;
  bool ended_ = false;
};

}  // namespace dnmap::bounded
