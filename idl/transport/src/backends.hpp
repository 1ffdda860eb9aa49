#pragma once
// The vendor backends, each compiled in its own library: both vendors generate dnmap.h.
#include <chrono>
#include <string>

#include "dnmap/transport/transport.hpp"

namespace dnmap::transport {

std::unique_ptr<Participant> make_fastdds_participant(const ParticipantConfig& config);
std::unique_ptr<Participant> make_cyclone_participant(const ParticipantConfig& config);

}  // namespace dnmap::transport
