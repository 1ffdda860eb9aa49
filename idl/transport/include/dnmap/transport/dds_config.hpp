#pragma once
// Which DDS set-up a program uses, by convention (docs/deploy.md, "DDS set-up"). Precedence, highest first:
//   profile: the program's own option (--dds-profile NAME|FILE, dds.profile; or the legacy --profile-dir /
//            dds.profile_dir, meaning its loopback profile), then the vendor's variable
//            (FASTRTPS_DEFAULT_PROFILES_FILE for Fast DDS, CYCLONEDDS_URI for Cyclone DDS), then the shipped
//            loopback profile (never the vendor's default: that multicasts on every interface);
//   domain:  the program's own option (--domain, dds.domain), then ROS_DOMAIN_ID, then 0.
// A NAME ("loopback", "lan", ...) is <profile dir>/<vendor>-<NAME>.xml; anything with a '/' or ending in
// ".xml" is a file.
#include <optional>
#include <string>
#include <vector>

#include "dnmap/config_table.hpp"
#include "dnmap/transport/transport.hpp"

namespace dnmap::transport {

struct DdsOptions {
  Vendor vendor = Vendor::fastdds;
  std::optional<int> domain;  // unset: ROS_DOMAIN_ID, else 0
  std::string profile;        // empty: the vendor's variable, else "loopback"
  std::string profile_dir;    // folder of the named profiles; empty: default_profile_dir()
  std::string security_dir;   // DDS-Security with this dnmap-pki.sh folder; empty: off
  std::string identity;       // the identity in it (required with security_dir)
};

// The environment variables that take part (unset and empty are the same).
struct DdsEnvironment {
  std::optional<std::string> fastdds_profiles_file;  // FASTRTPS_DEFAULT_PROFILES_FILE
  std::optional<std::string> cyclonedds_uri;         // CYCLONEDDS_URI
  std::optional<std::string> ros_domain_id;          // ROS_DOMAIN_ID
  static DdsEnvironment current();
};

struct ResolvedDds {
  ParticipantConfig config;
  std::string profile_source;  // "--dds-profile lan", "FASTRTPS_DEFAULT_PROFILES_FILE", "default", ...
  std::string domain_source;   // "--domain", "ROS_DOMAIN_ID", "default"
  std::string identity;        // the DDS-Security identity; empty: not secured
  std::string describe() const;  // one line for logs
};

// The DDS set-up as configuration keys, spelt the same in every program (dnmap/config_table.hpp):
// dds.vendor, dds.domain (-1: unset), dds.profile, dds.profile_dir, security.dir, security.identity.
// dnmap-server, dnmap-client and dnmap-viewer include it in their tables; their --vendor, --domain, ...
// options stand for these keys (dds_cli.hpp).
const ConfigTable<DdsOptions>& dds_config_table();

// Throws dnmap::Error naming the option or variable at fault (unknown profile name, bad ROS_DOMAIN_ID, ...).
// `option_name` is how the program spells its profile option in messages ("--dds-profile", "dds.profile").
ResolvedDds resolve_dds(const DdsOptions& options, const DdsEnvironment& env,
                        const std::string& option_name = "--dds-profile");

// The names of the profiles shipped for `vendor` in `profile_dir` (from <vendor>-<name>.xml).
std::vector<std::string> profile_names(Vendor vendor, const std::string& profile_dir);

// The participant profile a Fast DDS XML file makes participants from: the one marked
// is_default_profile="true", else the first; throws when the file has none.
std::string fastdds_participant_profile(const std::string& xml_file);

}  // namespace dnmap::transport
