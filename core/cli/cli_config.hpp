#pragma once
// The pipeline configuration a command runs with: defaults, then the YAML file, then every --set in order.
#include "dnmap/cli/cli_app.hpp"
#include "dnmap/config.hpp"

namespace dnmap::cli {

// Validated.
PipelineConfig config_from_options(const ConfigOptions& options);
// --print-config's output in the chosen format.
std::string print_config(const PipelineConfig& config, const PrintConfig& options);

}  // namespace dnmap::cli
