// The DDS set-up's configuration keys (dds_config.hpp). Apart from dds_config.cpp: it needs nothing of a
// vendor, so the configuration fuzzer builds it alone.
#include "dnmap/transport/dds_config.hpp"

namespace dnmap::transport {
namespace {

Vendor vendor_key(const std::string& name) {
  if (name == "fastdds") return Vendor::fastdds;
  if (name == "cyclonedds") return Vendor::cyclonedds;
  throw Error("unknown vendor '" + name + "'");
}

std::string vendor_text(Vendor vendor) {
  return vendor == Vendor::fastdds ? "fastdds" : "cyclonedds";
}

std::vector<ConfigEntry<DdsOptions>> entries() {
  using O = DdsOptions;
  ConfigEntry<O> domain{{"dds.domain", "integer in [-1, 232]", "DDS domain id (-1: ROS_DOMAIN_ID, else 0)"},
                        [](O& o, const std::string& text) {
                          const long long v = config_text::read_int("dds.domain", text);
                          if (v < -1 || v > 232) config_text::refuse("dds.domain", text, "integer in [-1, 232]");
                          o.domain = v < 0 ? std::nullopt : std::optional<int>(static_cast<int>(v));
                        },
                        [](const O& o) { return std::to_string(o.domain.value_or(-1)); }};
  return {
      enum_key<O>("dds.vendor", &O::vendor, vendor_key, vendor_text, {Vendor::fastdds, Vendor::cyclonedds},
                  "DDS implementation"),
      domain,
      text_key<O>("dds.profile", &O::profile,
                  "loopback, lan, or a vendor XML file (empty: FASTRTPS_DEFAULT_PROFILES_FILE or CYCLONEDDS_URI "
                  "when set, else loopback; docs/deploy.md)"),
      text_key<O>("dds.profile_dir", &O::profile_dir,
                  "folder of the named profiles <vendor>-<name>.xml (empty: the installed share/dnmap/dds)"),
      text_key<O>("security.dir", &O::security_dir,
                  "DDS-Security: the PKI folder made by deploy/security/dnmap-pki.sh (CAs, governance, CRL, one "
                  "folder per identity)"),
      text_key<O>("security.identity", &O::identity,
                  "the identity in security.dir: the folder holding cert.pem, key.pem, permissions.p7s (a "
                  "robot's default: its robot id)"),
  };
}

}  // namespace

const ConfigTable<DdsOptions>& dds_config_table() {
  static const ConfigTable<DdsOptions> table(entries());
  return table;
}

}  // namespace dnmap::transport
