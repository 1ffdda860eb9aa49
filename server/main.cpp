// dnmap-server: the mapping daemon. Configuration from one YAML file plus overrides; see --help.
#include <csignal>
#include <cstdio>
#include <iostream>

#include "dnmap/args.hpp"
#include "mapping_server.hpp"

namespace {

std::atomic<bool> g_stop{false};
void on_signal(int) {
  g_stop = true;
}

void usage() {
  std::cout
      << "usage: dnmap-server [--config FILE] [--set section.key=value ...] [--store DB] [--vendor "
         "fastdds|cyclonedds]\n"
         "                    [--domain N] [--dds-profile loopback|lan|FILE] [--print-config]\n\n"
         "Ingests submaps from robots over DDS (loopback profiles of dds.profile_dir), stores them in an "
         "SQLite\n"
         "database before acknowledging, trains one DNMap tile per region against one shared model, and\n"
         "publishes tiles and the model (transient-local: late joiners get the whole map). SIGINT/SIGTERM "
         "stop it;\n"
         "after a crash, a restart republishes the stored tiles and resumes the dirty regions.\n\n"
         "Keys (also every data/sampling/model/train key of `dnmap map --print-config`):\n";
  for (const auto& k : dnmap::server::server_keys())
    std::cout << "  " << k.name << "  " << k.range << "  " << k.help << "\n";
}

}  // namespace

int main(int argc, char** argv) {
  try {
    const dnmap::Args args(argc - 1, argv + 1, {"config", "set", "store", "vendor", "domain", "dds-profile"},
                           {"help", "print-config"});
    if (args.flag("help")) {
      usage();
      return 0;
    }
    if (!args.positional().empty()) throw dnmap::Error("unexpected argument '" + args.positional()[0] + "'");
    dnmap::server::ServerConfig config;
    if (auto file = args.get("config")) config = dnmap::server::load_server_config(*file);
    for (const auto& [key, value] : args.pairs()) {
      if (key == "set") {
        const auto eq = value.find('=');
        if (eq == std::string::npos) throw dnmap::Error("--set takes section.key=value, got '" + value + "'");
        dnmap::server::set_server_value(config, value.substr(0, eq), value.substr(eq + 1));
      } else if (key == "store") {
        dnmap::server::set_server_value(config, "server.store", value);
      } else if (key == "vendor") {
        dnmap::server::set_server_value(config, "dds.vendor", value);
      } else if (key == "domain") {
        dnmap::server::set_server_value(config, "dds.domain", value);
      } else if (key == "dds-profile") {
        dnmap::server::set_server_value(config, "dds.profile", value);
      }
    }
    config.validate();
    if (args.flag("print-config")) {
      std::cout << dnmap::server::to_yaml(config);
      return 0;
    }
    std::signal(SIGINT, on_signal);
    std::signal(SIGTERM, on_signal);
    auto participant = dnmap::server::make_participant(config);
    const int domain = participant->domain_id();
    dnmap::server::MappingServer server(config, std::move(participant));
    std::fprintf(stderr, "[dnmap-server] serving: store %s, %s domain %d%s, regions %.0f m (+%.1f m margin)\n",
                 config.store.c_str(), config.vendor.c_str(), domain,
                 config.security ? (", secured as " + config.security_identity).c_str() : "", config.region_size,
                 config.region_margin);
    server.run(g_stop);
    std::fprintf(stderr, "[dnmap-server] stopped\n");
    return 0;
  } catch (const dnmap::Error& e) {
    std::cerr << "dnmap-server: error: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "dnmap-server: internal error: " << e.what() << "\n";
    return 1;
  }
}
