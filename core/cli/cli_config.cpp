#include "cli_config.hpp"

namespace dnmap::cli {

PipelineConfig config_from_options(const ConfigOptions& options) {
  PipelineConfig config;
  apply_config_options(pipeline_config_table(), config, options);
  config.validate();
  return config;
}

std::string print_config(const PipelineConfig& config, const PrintConfig& options) {
  return print_config(pipeline_config_table(), config, options);
}

}  // namespace dnmap::cli
