#pragma once
// The DDS options every DDS program spells the same way (CLI11): --vendor, --domain, --dds-profile,
// --profile-dir, --security, --identity, bound to transport::DdsOptions (precedence: dds_config.hpp).
// Not installed: CLI11 stays a private build dependency of the programs.
#include <CLI/CLI.hpp>

#include "dnmap/transport/dds_config.hpp"

namespace dnmap::transport {

// In the option group "DDS". With `security` false, --security and --identity are left out.
void add_dds_options(CLI::App& app, DdsOptions& options, bool security = true);

}  // namespace dnmap::transport
