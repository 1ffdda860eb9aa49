#pragma once
// The tile envelope (docs/protocol.md, "Tile envelope"): a fixed little-endian header with region,
// versions, body format, sizes and CRC-32C checksums around an opaque body (the encoded map of one
// region). Decoding never trusts its input.
#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

namespace dnmap {

inline constexpr uint32_t kTileMagic = 0x544D4E44;  // "DNMT" in file order
inline constexpr uint16_t kTileFormatVersion = 1;
inline constexpr size_t kTileHeaderSize = 48;
inline constexpr size_t kTileMaxBody = 64u << 20;  // a region's encoded map never comes near this

// Tile versions (docs/protocol.md, "Versions and removals"). A region's versions count up from 1 by one
// per published change. A snapshot (or a removal's tile) whose version is the held one or at most
// kTileStaleWindow - 1 below it is stale and ignored; any other version replaces the held tile: a newer
// one, or a reset (a server restarted on another store, or a version from outside the server's sequence,
// e.g. 2^64 - 1, which the server's next snapshot replaces in turn: no version can hold a region for good).
inline constexpr uint64_t kTileStaleWindow = 16;
constexpr bool tile_version_is_stale(uint64_t held, uint64_t version) {
  return version <= held && held - version < kTileStaleWindow;
}

struct TileHeader {
  int32_t region_x = 0;
  int32_t region_y = 0;
  uint64_t tile_version = 0;
  uint64_t model_version = 0;
  uint32_t body_format = 0;  // what the body holds; 0 = opaque bytes
};

struct DecodedTile {
  TileHeader header;
  std::span<const uint8_t> body;  // a view into the decoded bytes
};

// Throws dnmap::Error when the body exceeds kTileMaxBody.
std::vector<uint8_t> encode_tile(const TileHeader& header, std::span<const uint8_t> body);

// Throws dnmap::Error saying what is wrong (truncated, bad magic, unknown version, oversized body,
// size mismatch, header or body checksum) for any input that is not exactly one valid envelope.
DecodedTile decode_tile(std::span<const uint8_t> bytes, size_t max_body = kTileMaxBody);

}  // namespace dnmap
