#include "dnmap/tile_codec.hpp"

#include <cstdio>
#include <cstring>
#include <string>
#include <type_traits>

#include "dnmap/crc32c.hpp"
#include "dnmap/types.hpp"

namespace dnmap {
namespace {

// Little-endian field access independent of the host's byte order and alignment.
template <class T>
void put(uint8_t* at, T value) {
  using U = std::make_unsigned_t<T>;
  const U u = static_cast<U>(value);
  for (size_t i = 0; i < sizeof(T); ++i) at[i] = static_cast<uint8_t>(u >> (8 * i));
}
template <class T>
T get(const uint8_t* at) {
  using U = std::make_unsigned_t<T>;
  U u = 0;
  for (size_t i = 0; i < sizeof(T); ++i) u |= static_cast<U>(static_cast<U>(at[i]) << (8 * i));
  return static_cast<T>(u);
}

// Header layout (byte offsets).
constexpr size_t kMagic = 0, kVersion = 4, kHeaderSize = 6, kRegionX = 8, kRegionY = 12, kTileVersion = 16,
                 kModelVersion = 24, kBodyFormat = 32, kBodySize = 36, kBodyCrc = 40, kHeaderCrc = 44;

std::string hex(uint32_t v) {
  char buf[11];
  std::snprintf(buf, sizeof buf, "0x%08x", v);
  return buf;
}

}  // namespace

std::vector<uint8_t> encode_tile(const TileHeader& h, std::span<const uint8_t> body) {
  if (body.size() > kTileMaxBody) {
    throw Error("tile body of " + std::to_string(body.size()) + " bytes exceeds " +
                std::to_string(kTileMaxBody));
  }
  std::vector<uint8_t> out(kTileHeaderSize + body.size());
  uint8_t* p = out.data();
  put<uint32_t>(p + kMagic, kTileMagic);
  put<uint16_t>(p + kVersion, kTileFormatVersion);
  put<uint16_t>(p + kHeaderSize, static_cast<uint16_t>(kTileHeaderSize));
  put<int32_t>(p + kRegionX, h.region_x);
  put<int32_t>(p + kRegionY, h.region_y);
  put<uint64_t>(p + kTileVersion, h.tile_version);
  put<uint64_t>(p + kModelVersion, h.model_version);
  put<uint32_t>(p + kBodyFormat, h.body_format);
  put<uint32_t>(p + kBodySize, static_cast<uint32_t>(body.size()));
  put<uint32_t>(p + kBodyCrc, crc32c(body));
  put<uint32_t>(p + kHeaderCrc, crc32c({p, kHeaderCrc}));
  if (!body.empty()) std::memcpy(p + kTileHeaderSize, body.data(), body.size());
  return out;
}

DecodedTile decode_tile(std::span<const uint8_t> bytes, size_t max_body) {
  if (bytes.size() < kTileHeaderSize) {
    throw Error("tile truncated: " + std::to_string(bytes.size()) + " bytes, the header alone is " +
                std::to_string(kTileHeaderSize));
  }
  const uint8_t* p = bytes.data();
  if (const auto magic = get<uint32_t>(p + kMagic); magic != kTileMagic) {
    throw Error("not a tile: magic " + hex(magic) + ", expected " + hex(kTileMagic));
  }
  if (const auto version = get<uint16_t>(p + kVersion); version != kTileFormatVersion) {
    throw Error("tile format version " + std::to_string(version) + " is not supported (this build reads " +
                std::to_string(kTileFormatVersion) + ")");
  }
  if (const auto hs = get<uint16_t>(p + kHeaderSize); hs != kTileHeaderSize) {
    throw Error("tile header size " + std::to_string(hs) + " is not " + std::to_string(kTileHeaderSize));
  }
  // The header checksum comes before any size is trusted.
  const auto header_crc = get<uint32_t>(p + kHeaderCrc);
  if (const auto c = crc32c({p, kHeaderCrc}); c != header_crc) {
    throw Error("tile header corrupt: crc32c " + hex(c) + ", header says " + hex(header_crc));
  }
  const size_t body_size = get<uint32_t>(p + kBodySize);
  if (body_size > max_body) {
    throw Error("tile body of " + std::to_string(body_size) + " bytes exceeds the limit " +
                std::to_string(max_body));
  }
  const size_t have = bytes.size() - kTileHeaderSize;
  if (have < body_size) {
    throw Error("tile truncated: body has " + std::to_string(have) + " of " + std::to_string(body_size) +
                " bytes");
  }
  if (have > body_size) {
    throw Error("tile has " + std::to_string(have - body_size) + " trailing bytes after a " +
                std::to_string(body_size) + "-byte body");
  }
  DecodedTile t;
  t.body = bytes.subspan(kTileHeaderSize, body_size);
  const auto body_crc = get<uint32_t>(p + kBodyCrc);
  if (const auto c = crc32c(t.body); c != body_crc) {
    throw Error("tile body corrupt: crc32c " + hex(c) + ", header says " + hex(body_crc));
  }
  t.header.region_x = get<int32_t>(p + kRegionX);
  t.header.region_y = get<int32_t>(p + kRegionY);
  t.header.tile_version = get<uint64_t>(p + kTileVersion);
  t.header.model_version = get<uint64_t>(p + kModelVersion);
  t.header.body_format = get<uint32_t>(p + kBodyFormat);
  return t;
}

}  // namespace dnmap
