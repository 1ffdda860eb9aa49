#include "cli_config.hpp"

namespace dnmap::cli {

PipelineConfig config_from_options(const ConfigOptions& options) {
  PipelineConfig config = options.file.empty() ? PipelineConfig{} : load_config(options.file);
  for (const auto& [key, value] : options.sets) set_config_value(config, key, value);
  config.validate();
  return config;
}

std::string print_config(const PipelineConfig& config, const PrintConfig& options) {
  return options.format == "markdown" ? to_markdown(config) : to_yaml(config);
}

}  // namespace dnmap::cli
