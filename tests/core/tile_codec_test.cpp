// The tile envelope against its documented byte layout, and its decoder against every kind of
// damaged input.
#include <gtest/gtest.h>

#include "dnmap/crc32c.hpp"
#include "dnmap/tile_codec.hpp"
#include "dnmap/types.hpp"

namespace dnmap {
namespace {

std::vector<uint8_t> body_bytes(size_t n) {
  std::vector<uint8_t> b(n);
  uint32_t x = 12345;
  for (auto& v : b) {
    x = x * 1664525u + 1013904223u;
    v = static_cast<uint8_t>(x >> 24);
  }
  return b;
}

const TileHeader kHeader{-3, 7, 0x0102030405060708ull, 42, 1};

TEST(TileCodec, HeaderBytesFollowTheDocumentedLayout) {
  const auto body = body_bytes(5);
  const auto out = encode_tile(kHeader, body);
  ASSERT_EQ(out.size(), 48u + 5u);
  // docs/protocol.md, "Tile envelope": every field little-endian at a fixed offset.
  const std::vector<uint8_t> expected_prefix = {
      'D',  'N',  'M',  'T',                           // magic
      1,    0,                                         // format version
      48,   0,                                         // header size
      0xfd, 0xff, 0xff, 0xff,                          // region_x = -3
      7,    0,    0,    0,                             // region_y
      0x08, 0x07, 0x06, 0x05, 0x04, 0x03, 0x02, 0x01,  // tile_version
      42,   0,    0,    0,    0,    0,    0,    0,     // model_version
      1,    0,    0,    0,                             // body format
      5,    0,    0,    0};                            // body size
  EXPECT_TRUE(std::equal(expected_prefix.begin(), expected_prefix.end(), out.begin()));
  const uint32_t body_crc = crc32c(body);
  EXPECT_EQ(out[40] | out[41] << 8 | out[42] << 16 | static_cast<uint32_t>(out[43]) << 24, body_crc);
  const uint32_t header_crc = crc32c({out.data(), 44});
  EXPECT_EQ(out[44] | out[45] << 8 | out[46] << 16 | static_cast<uint32_t>(out[47]) << 24, header_crc);
  EXPECT_TRUE(std::equal(body.begin(), body.end(), out.begin() + 48));
}

TEST(TileCodec, RoundTripsHeaderAndBody) {
  for (const size_t n : {size_t{0}, size_t{1}, size_t{1000}, size_t{4} << 20}) {
    const auto body = body_bytes(n);
    const auto bytes = encode_tile(kHeader, body);
    const DecodedTile t = decode_tile(bytes);
    EXPECT_EQ(t.header.region_x, kHeader.region_x);
    EXPECT_EQ(t.header.region_y, kHeader.region_y);
    EXPECT_EQ(t.header.tile_version, kHeader.tile_version);
    EXPECT_EQ(t.header.model_version, kHeader.model_version);
    EXPECT_EQ(t.header.body_format, kHeader.body_format);
    ASSERT_EQ(t.body.size(), n);
    EXPECT_TRUE(std::equal(body.begin(), body.end(), t.body.begin()));
  }
}

TEST(TileCodec, RejectsEveryTruncationAndTrailingBytes) {
  const auto bytes = encode_tile(kHeader, body_bytes(200));
  for (size_t n = 0; n < bytes.size(); ++n) {
    EXPECT_THROW(decode_tile({bytes.data(), n}), Error) << "length " << n;
  }
  auto longer = bytes;
  longer.push_back(0);
  EXPECT_THROW(decode_tile(longer), Error);
}

TEST(TileCodec, RejectsEverySingleBitFlip) {
  const auto bytes = encode_tile(kHeader, body_bytes(100));
  for (size_t i = 0; i < bytes.size(); ++i) {
    for (int bit = 0; bit < 8; ++bit) {
      auto damaged = bytes;
      damaged[i] ^= static_cast<uint8_t>(1u << bit);
      EXPECT_THROW(decode_tile(damaged), Error) << "byte " << i << " bit " << bit;
    }
  }
}

TEST(TileCodec, RejectsOversizedBodyBeforeReadingIt) {
  const auto bytes = encode_tile(kHeader, body_bytes(1000));
  EXPECT_NO_THROW(decode_tile(bytes, 1000));
  try {
    decode_tile(bytes, 999);
    FAIL() << "accepted a body above the limit";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("exceeds"), std::string::npos) << e.what();
  }
  EXPECT_THROW(encode_tile(kHeader, std::span<const uint8_t>(bytes.data(), kTileMaxBody + 1)), Error);
}

TEST(TileCodec, NamesWhatIsWrong) {
  auto bytes = encode_tile(kHeader, body_bytes(10));
  const auto message = [](std::span<const uint8_t> b) {
    try {
      decode_tile(b);
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  auto bad_magic = bytes;
  bad_magic[0] = 'X';
  EXPECT_NE(message(bad_magic).find("magic"), std::string::npos);
  auto bad_version = bytes;
  bad_version[4] = 2;
  EXPECT_NE(message(bad_version).find("version 2"), std::string::npos);
  auto bad_body = bytes;
  bad_body.back() ^= 0x10;
  EXPECT_NE(message(bad_body).find("body corrupt"), std::string::npos);
  auto bad_header = bytes;
  bad_header[20] ^= 0x01;
  EXPECT_NE(message(bad_header).find("header corrupt"), std::string::npos);
  EXPECT_NE(message({bytes.data(), 30}).find("truncated"), std::string::npos);
}

}  // namespace
}  // namespace dnmap
