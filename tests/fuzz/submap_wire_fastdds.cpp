// Fast DDS's half of the submap conversion fuzzer (submap_wire.hpp): the payload deserialized by the
// generated SubmapPubSubType behind the backend's guard, as Fast DDS's DataReader does when the backend
// takes a sample.
#include <fastcdr/Cdr.h>
#include <fastcdr/FastBuffer.h>

#include <cstdlib>
#include <cstring>

#include "fastdds_submap.hpp"
#include "submap_wire.hpp"

namespace dnmap::fuzz {

std::optional<Submap> fastdds_received_submap(std::span<const uint8_t> bytes) {
  eprosima::fastrtps::rtps::SerializedPayload_t payload(static_cast<uint32_t>(bytes.size()));
  if (!bytes.empty()) std::memcpy(payload.data, bytes.data(), bytes.size());
  payload.length = static_cast<uint32_t>(bytes.size());
  transport::fastdds_wire::Guarded<dnmap_msgs::SubmapPubSubType> type;
  dnmap_msgs::Submap wire;
  transport::fastdds_wire::undecodable_sample() = false;
  const bool decoded = type.deserialize(&payload, &wire);
  if (decoded == transport::fastdds_wire::undecodable_sample()) std::abort();  // the flag tells the reader
  if (!decoded) return std::nullopt;
  const dnmap_msgs::Submap sample = wire;  // what the conversion moves from, kept to check against
  Submap s;
  try {
    transport::fastdds_wire::submap_from_wire(wire, s);
  } catch (const transport::MalformedSubmap& e) {
    // Refused only when the points are not triples, naming the sample's own robot and sequence.
    if (sample.points().size() % 3 == 0 || e.robot_id != sample.robot_id() || e.seq != sample.seq())
      std::abort();
    return std::nullopt;
  }
  if (sample.points().size() % 3 != 0 || 3 * s.points.size() != sample.points().size()) std::abort();
  if (!s.points.empty() &&
      std::memcmp(s.points.data(), sample.points().data(), sample.points().size() * 4) != 0)
    std::abort();
  if (s.intensity.size() != sample.intensity().size() ||
      (!s.intensity.empty() &&
       std::memcmp(s.intensity.data(), sample.intensity().data(), s.intensity.size() * 4)))
    std::abort();
  if (s.robot_id != sample.robot_id() || s.frame_id != sample.frame_id() || s.sequence != sample.seq())
    std::abort();
  return s;
}

std::vector<std::vector<uint8_t>> fastdds_payloads(const Submap& submap) {
  dnmap_msgs::Submap wire;
  transport::fastdds_wire::submap_to_wire(submap, wire);
  dnmap_msgs::SubmapPubSubType type;
  std::vector<std::vector<uint8_t>> out;
  // The type's own serialize (what a writer sends: the host's byte order), then big-endian by fastcdr.
  eprosima::fastrtps::rtps::SerializedPayload_t payload(type.getSerializedSizeProvider(&wire)());
  if (!type.serialize(&wire, &payload)) std::abort();
  out.emplace_back(payload.data, payload.data + payload.length);
  std::vector<char> big(payload.max_size);
  eprosima::fastcdr::FastBuffer buffer(big.data(), big.size());
  eprosima::fastcdr::Cdr cdr(buffer, eprosima::fastcdr::Cdr::BIG_ENDIANNESS, eprosima::fastcdr::Cdr::DDS_CDR);
  cdr.serialize_encapsulation();
  wire.serialize(cdr);
  out.emplace_back(big.begin(), big.begin() + static_cast<std::ptrdiff_t>(cdr.getSerializedDataLength()));
  return out;
}

}  // namespace dnmap::fuzz
