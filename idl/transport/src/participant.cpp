#include "dnmap/transport/transport.hpp"

#include "backends.hpp"
#include "dnmap/types.hpp"

namespace dnmap::transport {

Vendor parse_vendor(std::string_view name) {
  if (name == "fastdds" || name == "fast") return Vendor::fastdds;
  if (name == "cyclonedds" || name == "cyclone") return Vendor::cyclonedds;
  std::string enabled;
  for (const Vendor v : available_vendors())
    enabled += std::string(enabled.empty() ? "" : ", ") + vendor_name(v);
  throw Error("transport vendor '" + std::string(name) + "' is not one of: " + enabled);
}

const char* vendor_name(Vendor vendor) {
  return vendor == Vendor::fastdds ? "fastdds" : "cyclonedds";
}

std::vector<Vendor> available_vendors() {
  std::vector<Vendor> v;
#ifdef DNMAP_WITH_FASTDDS
  v.push_back(Vendor::fastdds);
#endif
#ifdef DNMAP_WITH_CYCLONEDDS
  v.push_back(Vendor::cyclonedds);
#endif
  return v;
}

std::unique_ptr<Participant> Participant::create(const ParticipantConfig& config) {
  switch (config.vendor) {
    case Vendor::fastdds:
#ifdef DNMAP_WITH_FASTDDS
      return make_fastdds_participant(config);
#else
      throw Error("transport vendor fastdds is not built (DNMAP_WITH_FASTDDS=OFF)");
#endif
    case Vendor::cyclonedds:
#ifdef DNMAP_WITH_CYCLONEDDS
      return make_cyclone_participant(config);
#else
      throw Error("transport vendor cyclonedds is not built (DNMAP_WITH_CYCLONEDDS=OFF)");
#endif
  }
  throw Error("transport: unknown vendor");
}

}  // namespace dnmap::transport
