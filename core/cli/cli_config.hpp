#pragma once
// Options every pipeline command shares: --config FILE and repeated --set section.key=value.
#include <set>
#include <string>

#include "dnmap/args.hpp"
#include "dnmap/config.hpp"

namespace dnmap::cli {

// The option names above, merged into a command's own.
std::set<std::string> with_config_options(std::set<std::string> options);
// Defaults, then the YAML file, then every --set in order; validated.
PipelineConfig config_from_args(const Args& args);
constexpr const char* kConfigHelp =
    "  --config FILE          YAML file with sections data, sampling, model, train, mesh, eval\n"
    "  --set SECTION.KEY=V    override one key (repeatable); `dnmap map --print-config` lists them all\n";

}  // namespace dnmap::cli
