// dnmap-server: the mapping daemon. Configuration from one YAML file plus overrides; see --help.
#include <atomic>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <iostream>

#include "dnmap/cli/cli_app.hpp"
#include "dnmap/server/mapping_server.hpp"

namespace {

std::atomic<bool> g_stop{false};
void on_signal(int) {
  g_stop = true;
}

std::string key_list() {
  std::string out = "Keys (also every data/sampling/model/train key of `dnmap map --print-config`):\n";
  for (const auto& k : dnmap::server::server_config_table().keys())
    if (!dnmap::pipeline_config_table().contains(k.name)) out += "  " + k.name + "  " + k.range + "  " + k.help + "\n";
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  using namespace dnmap;
  CLI::App app{
      "dnmap-server: ingests submaps from robots over DDS, stores them in an SQLite database before\n"
      "acknowledging, trains one DNMap tile per region against one shared model, and publishes tiles and "
      "the\n"
      "model (transient-local: late joiners get the whole map). SIGINT/SIGTERM stop it; after a crash, a\n"
      "restart republishes the stored tiles and resumes the dirty regions. Progress and logs on stderr."};
  cli::setup_app(app, "dnmap-server");
  app.footer(key_list());
  cli::ConfigOptions options;  // the file, then --set and the options that stand for a key, in the order given
  cli::PrintConfig print;
  cli::add_config_options(app, options, "YAML file with the sections below", "dnmap-server --print-config");
  cli::KeyValues& keys = options.sets;
  cli::add_key_option(app, "-s,--store", keys, "server.store", "as --set server.store=DB")->type_name("DB");
  cli::add_key_option(app, "--vendor", keys, "dds.vendor", "as --set dds.vendor=V")
      ->type_name("fastdds|cyclonedds")
      ->check(CLI::IsMember({"fastdds", "cyclonedds"}));
  cli::add_key_option(app, "--domain", keys, "dds.domain",
                      "as --set dds.domain=N (-1: ROS_DOMAIN_ID, else 0)")
      ->type_name("N")
      ->check(CLI::Range(-1, 232));
  cli::add_key_option(app, "--dds-profile", keys, "dds.profile",
                      "as --set dds.profile=P (loopback, lan or a file)")
      ->type_name("NAME|FILE");
  cli::add_print_config(app, print);
  return cli::run_app(app, argc, argv, [&] {
    server::ServerConfig config;
    cli::apply_config_options(server::server_config_table(), config, options);
    config.validate();
    if (print.print) {
      std::cout << (print.format == "markdown" ? server::to_markdown(config) : server::to_yaml(config));
      return cli::kExitOk;
    }
    std::signal(SIGINT, on_signal);
    std::signal(SIGTERM, on_signal);
    auto participant = server::make_participant(config);
    const int domain = participant->domain_id();
    const auto t0 = std::chrono::steady_clock::now();
    std::fprintf(stderr, "[dnmap-server] opening store %s\n", config.store.c_str());
    server::MappingServer server(config, std::move(participant));
    std::fprintf(
        stderr,
        "[dnmap-server] store open (%.1f s); serving: %s domain %d%s, regions %.0f m (+%.1f m margin)\n",
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), config.vendor.c_str(),
        domain, config.security ? (", secured as " + config.security_identity).c_str() : "",
        config.region_size, config.region_margin);
    server.run(g_stop);
    std::fprintf(stderr, "[dnmap-server] stopped\n");
    return cli::kExitOk;
  });
}
