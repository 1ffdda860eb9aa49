#pragma once
// The submap conversion fuzzer's two vendor halves (each vendor generates a header named dnmap.h, so each
// is compiled on its own, as the transport backends are). Each takes the bytes of a received sample's
// serialized payload (encapsulation header, then XCDR1), deserializes them with that vendor's own code as
// its reader does, converts the sample with the backend's conversion (idl/transport/src/*_submap.hpp) and
// aborts when the result breaks an invariant of the conversion. Nullopt: the vendor could not decode the
// bytes, or the conversion refused the sample (MalformedSubmap), as the server's receiver would.
#include <cstdint>
#include <optional>
#include <span>
#include <vector>

#include "dnmap/submap.hpp"

namespace dnmap::fuzz {

std::optional<Submap> fastdds_received_submap(std::span<const uint8_t> payload);
std::optional<Submap> cyclone_received_submap(std::span<const uint8_t> payload);

// Serialized payloads of `submap` (little- and big-endian), as the vendor's writer sends them: seeds.
std::vector<std::vector<uint8_t>> fastdds_payloads(const Submap& submap);
std::vector<std::vector<uint8_t>> cyclone_payloads(const Submap& submap);

}  // namespace dnmap::fuzz
