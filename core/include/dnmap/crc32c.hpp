#pragma once
// CRC-32C (Castagnoli), software table: the checksum of model files and tiles.
#include <cstddef>
#include <cstdint>
#include <span>

namespace dnmap {

// crc32c("123456789") == 0xE3069283. Pass a previous result as `crc` to continue over more bytes.
uint32_t crc32c(std::span<const uint8_t> bytes, uint32_t crc = 0);

}  // namespace dnmap
