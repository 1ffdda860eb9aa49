#include "cli_config.hpp"

namespace dnmap::cli {

std::set<std::string> with_config_options(std::set<std::string> options) {
  options.insert("config");
  options.insert("set");
  return options;
}

PipelineConfig config_from_args(const Args& args) {
  PipelineConfig config = args.has("config") ? load_config(args.require("config")) : PipelineConfig{};
  for (const auto& [key, value] : args.pairs())
    if (key == "set") apply_override(config, value);
  config.validate();
  return config;
}

}  // namespace dnmap::cli
