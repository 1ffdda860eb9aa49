#pragma once
// Test-time fault injection: packet loss made by the DDS vendors' own test mechanisms, for the lossy-link
// tests (docs/operations.md, "Loss injection in tests"). Production never sets any of this; unset, the
// transport is exactly the one the profiles describe.
//   Fast DDS: the environment variable below, read when a participant is created. Its UDPv4 transports
//             become Fast DDS's test_UDPv4TransportDescriptor (same buffers, interfaces and peers), whose
//             message filter drops each outgoing RTPS message with the given probability.
//   Cyclone DDS: a configuration element, no code: Internal/Test/XmitLossiness (outgoing packets dropped,
//             per mille), e.g. CYCLONEDDS_URI="file://.../cyclonedds-loopback.xml,file://.../tests/dds/
//             cyclonedds-loss.xml".
#include <cstdint>

namespace dnmap::transport {

// Percent (0 to 100, decimals allowed) of outgoing RTPS messages every Fast DDS participant of the process
// drops; unset, empty or 0: no loss. Anything else is refused with an error naming the variable.
inline constexpr const char* kFastddsDropPercentVariable = "DNMAP_TEST_FASTDDS_DROP_PERCENT";

struct InjectedLoss {
  uint64_t messages = 0;  // outgoing RTPS messages (per destination) the injector saw
  uint64_t dropped = 0;   // of which it dropped
};

// Totals over every Fast DDS participant this process made with the injector on (zeros without Fast DDS).
InjectedLoss fastdds_injected_loss();

}  // namespace dnmap::transport
