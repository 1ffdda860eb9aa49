#pragma once
// The map delta (docs/protocol.md, "Map delta body"): a region's baked map as the change from a base
// version the client already holds: the newly allocated leaves and the corner rows (codes, shine
// features, continuous rows) whose stored values differ, in the new map's canonical row order. A full
// snapshot is the delta from nothing (base version 0). The shared model (decoder, component sets) is
// not carried: the tile names its version and the decoder side derives the baked offsets from it.
#include <cstdint>
#include <span>
#include <vector>

#include "dnmap/baked_map.hpp"
#include "dnmap/neural_map.hpp"

namespace dnmap {

inline constexpr uint32_t kMapDeltaMagic = 0x444D4E44;  // "DNMD" in file order
// 2: the config holds the interpolation; 3: a delta (not a snapshot) codes its codes and binary16 rows as
// residuals against the base, zstd-compressed; 4: snapshots too, and a new corner's code against its
// initial code (initial_code, dnmap/model_config.hpp). Versions 2 and 3 (stored snapshots, older servers'
// deltas) are still read.
inline constexpr uint16_t kMapDeltaVersion = 4;

struct MapDeltaSummary {
  uint64_t base_version = 0;  // 0: a full snapshot
  uint64_t new_leaves = 0;
  uint64_t changed_rows = 0;  // over every row group
};

// The change from `base` (tile version `base_version`, or nullptr and 0 for a full snapshot) to `next`.
// Throws dnmap::Error when `next` is not an extension of `base` (another configuration, or a leaf of
// `base` missing from `next`): then only a snapshot can describe it.
// `format_version` 2 or 3 writes an older format (for readers that predate the current one).
std::vector<uint8_t> encode_map_delta(const BakedMap* base, uint64_t base_version, const BakedMap& next,
                                      uint16_t format_version = kMapDeltaVersion);

// `next` with the float rows (continuous rows, shine features) of every corner that `published` also
// holds and whose values moved by at most `tolerance` in every component put back to the published
// values: the map a publisher sends instead of `next`, so that a delta against `published` leaves those
// rows out. Codes and new corners are always `next`'s. What clients hold then lags the trained map by at
// most `tolerance` per component; a row is sent once its drift exceeds it. `tolerance` 0, another
// configuration or a leaf of `published` missing from `next`: `next` as it is.
BakedMap settle_onto(const BakedMap& published, const BakedMap& next, float tolerance);

// `next` as a draft: its continuous rows (dnmap with half_continuous) kept to `mantissa_bits` of binary16's
// 10 (round to nearest, ties to even), except that a row `published` holds (the same corner) stays the
// published row when every component moved by at most `tolerance` (as settle_onto), and otherwise each
// component keeps the published value where that is at least as near the trained one. So a draft's rows
// cost a few bits each and one that barely moved is not re-sent; the refinement that follows publishes
// them exactly. `published` may be null (a region's first version); `mantissa_bits` 10 with `tolerance`
// 0 (or another mode) returns `next`.
BakedMap coarsen_rows(const BakedMap* published, const BakedMap& next, int mantissa_bits, float tolerance = 0.0f);
// A binary16 value rounded to `mantissa_bits` (0..10) significant bits after the leading one (to nearest,
// ties to even; a value that would round to infinity, and infinities and NaNs, are returned as they are).
uint16_t round_half_mantissa(uint16_t h, int mantissa_bits);

// Reads the fixed header only (magic, format version, base version); throws dnmap::Error when it is not
// a map delta.
uint64_t map_delta_base(std::span<const uint8_t> body);

// `base` with the delta applied (base == nullptr only for a snapshot), the shared parts derived from
// `shared`. Throws dnmap::Error naming the fault for any input that is not a valid delta against this
// base. Allocations are bounded by `limits` and by what the body and the base hold: the new leaves by the
// base's finest corners plus the finest rows the body lists (each new leaf's corner leaf + (0, 0, 0) is a
// base corner or a listed new one), every level's corners by the base's plus the rows listed there, each
// checked before or while the octree is built, never after.
BakedMap apply_map_delta(const BakedMap* base, std::span<const uint8_t> body, const SharedModel& shared,
                         MapDeltaSummary* summary = nullptr, const MapLimits& limits = kTileMapLimits);

}  // namespace dnmap
