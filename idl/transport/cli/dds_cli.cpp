#include "dds_cli.hpp"

namespace dnmap::transport {

void add_dds_options(CLI::App& app, DdsOptions& o, bool security) {
  const char* group = "DDS";
  app.add_option(
         "--vendor", [&o](const CLI::results_t& r) { return o.vendor = parse_vendor(r.front()), true; },
         "DDS implementation (default fastdds)")
      ->type_name("fastdds|cyclonedds")
      ->check(CLI::IsMember({"fastdds", "cyclonedds"}))
      ->group(group);
  app.add_option("--domain", o.domain, "DDS domain (default: ROS_DOMAIN_ID, else 0)")
      ->type_name("N")
      ->check(CLI::Range(0, 232))
      ->group(group);
  app.add_option(
         "--dds-profile", o.profile,
         "loopback, lan, or a vendor XML file (default: FASTRTPS_DEFAULT_PROFILES_FILE or CYCLONEDDS_URI "
         "when set, else loopback; docs/deploy.md)")
      ->type_name("NAME|FILE")
      ->group(group);
  app.add_option("--profile-dir", o.profile_dir,
                 "folder of the named profiles (default: the installed share/dnmap/dds)")
      ->type_name("DIR")
      ->check(CLI::ExistingDirectory)
      ->group(group);
  if (!security) return;
  app.add_option("--security", o.security_dir,
                 "DDS-Security with the PKI folder of deploy/security/dnmap-pki.sh")
      ->type_name("DIR")
      ->check(CLI::ExistingDirectory)
      ->group(group);
  app.add_option("--identity", o.identity, "the identity in it (a robot's default: its --robot-id)")
      ->type_name("NAME")
      ->group(group);
}

}  // namespace dnmap::transport
