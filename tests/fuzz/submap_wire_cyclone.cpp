// Cyclone DDS's half of the submap conversion fuzzer (submap_wire.hpp): the payload checked and byte-swapped
// by dds_stream_normalize_data, then read into the generated C struct by dds_stream_read, as Cyclone's
// default serdata does for a sample that arrives and is taken; the sample freed as Cyclone frees it.
#include <dds/ddsi/ddsi_cdrstream.h>

#include <cstdlib>
#include <cstring>

#include "cyclone_submap.hpp"
#include "submap_wire.hpp"

namespace dnmap::fuzz {
namespace {

constexpr uint32_t kXcdr1 = 1;  // CDR_ENC_VERSION_1: the encoding of our @final types
constexpr bool kLittleEndianHost = __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__;

}  // namespace

std::optional<Submap> cyclone_received_submap(std::span<const uint8_t> bytes) {
  // The encapsulation header: CDR big-endian (00 00) or little-endian (00 01), two option bytes.
  if (bytes.size() < 4 || bytes[0] != 0 || bytes[1] > 1) return std::nullopt;
  const bool little = bytes[1] == 1;
  const uint32_t size = static_cast<uint32_t>(bytes.size() - 4);
  std::vector<uint64_t> aligned(size / 8 + 1);  // Cyclone's receive buffers are 8-byte aligned (never null)
  char* data = reinterpret_cast<char*>(aligned.data());
  if (size > 0) std::memcpy(data, bytes.data() + 4, size);
  const uint32_t* ops = dnmap_msgs_Submap_desc.m_ops;
  uint32_t offset = 0;
  if (dds_stream_normalize_data(data, &offset, size, little != kLittleEndianHost, kXcdr1, ops) == nullptr)
    return std::nullopt;
  if (offset > size) std::abort();
  dds_istream_t is;
  dds_istream_init(&is, size, data, kXcdr1);
  dnmap_msgs_Submap wire{};
  dds_stream_read(&is, reinterpret_cast<char*>(&wire), ops);
  dds_istream_fini(&is);
  std::optional<Submap> out;
  bool refused = false;
  Submap s;
  try {
    transport::cyclone_wire::submap_from_wire(wire, s);
    out = std::move(s);
  } catch (const transport::MalformedSubmap& e) {
    refused = true;
    if (e.robot_id != transport::cyclone_wire::copy_str(wire.robot_id) || e.seq != wire.seq) std::abort();
  }
  const auto& p = wire.points;
  if (refused != (p._length % 3 != 0)) std::abort();  // refused exactly when the points are not triples
  if (out) {
    if (3 * out->points.size() != p._length) std::abort();
    if (p._length > 0 && std::memcmp(out->points.data(), p._buffer, size_t{p._length} * 4) != 0) std::abort();
    const auto& in = wire.intensity;
    if (out->intensity.size() != in._length ||
        (in._length > 0 && std::memcmp(out->intensity.data(), in._buffer, size_t{in._length} * 4) != 0))
      std::abort();
    if (out->robot_id != transport::cyclone_wire::copy_str(wire.robot_id) || out->sequence != wire.seq)
      std::abort();
  }
  dds_stream_free_sample(&wire, ops);
  return out;
}

std::vector<std::vector<uint8_t>> cyclone_payloads(const Submap& submap) {
  dnmap_msgs_Submap wire{};
  transport::cyclone_wire::submap_to_wire(submap, wire);
  std::vector<std::vector<uint8_t>> out;
  for (const bool little : {true, false}) {
    dds_ostream_t os;
    dds_ostream_init(&os, 0, kXcdr1);
    if (little) {
      dds_stream_writeLE(reinterpret_cast<dds_ostreamLE_t*>(&os), reinterpret_cast<const char*>(&wire),
                         dnmap_msgs_Submap_desc.m_ops);
    } else {
      dds_stream_writeBE(reinterpret_cast<dds_ostreamBE_t*>(&os), reinterpret_cast<const char*>(&wire),
                         dnmap_msgs_Submap_desc.m_ops);
    }
    std::vector<uint8_t> bytes = {0, static_cast<uint8_t>(little ? 1 : 0), 0, 0};
    bytes.insert(bytes.end(), os.m_buffer, os.m_buffer + os.m_index);
    dds_ostream_fini(&os);
    out.push_back(std::move(bytes));
  }
  return out;
}

}  // namespace dnmap::fuzz
