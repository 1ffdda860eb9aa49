#pragma once
// The DDS options every DDS program spells the same way (CLI11): --vendor, --domain, --dds-profile,
// --profile-dir, --security, --identity. Each stands for its key of transport::dds_config_table()
// (dds.vendor, dds.domain, ...) and is recorded where it stands on the command line, as a --set would be
// (cli_app.hpp); precedence against the environment: dds_config.hpp.
// Not installed: CLI11 stays a private build dependency of the programs.
#include <CLI/CLI.hpp>

#include "dnmap/cli/cli_app.hpp"
#include "dnmap/transport/dds_config.hpp"

namespace dnmap::transport {

// In the option group "DDS". With `security` false, --security and --identity are left out.
void add_dds_options(CLI::App& app, cli::KeyValues& keys, bool security = true);

}  // namespace dnmap::transport
