#pragma once
// What every dnmap program's command line shares (CLI11): the version, the options of the pipeline's
// configuration, and one way to parse and run with the same exit codes everywhere:
//   0 success (and -h/--help, --version), 1 the job ran and failed, 2 bad usage or bad input
//   (an unknown option, a value out of range: the message on stderr names it).
#include <CLI/CLI.hpp>

#include <functional>
#include <string>
#include <utility>
#include <vector>

#include "dnmap/config_table.hpp"

namespace dnmap::cli {

constexpr int kExitOk = 0;
constexpr int kExitFailed = 1;
constexpr int kExitUsage = 2;

// The project's version (CMake's project(VERSION), the one definition).
const char* version();

// A subcommand's work, chosen while parsing and run after it.
using Action = std::function<int()>;

// Sets what every program has: -h/--help at every level (generated), --version, and a help layout.
void setup_app(CLI::App& app, const std::string& program);
// Makes `sub` choose `run` as the action when it appears on the command line.
void on_selected(CLI::App& sub, Action& action, Action run);

// Parses, then runs `body`. Help and version go to stdout (exit 0); parse errors and dnmap::Error go to
// stderr as "<program> <subcommand>: error: ..." (exit 2); any other exception exits 1.
int run_app(CLI::App& app, int argc, const char* const* argv, const std::function<int()>& body);

// Options given as "key=value" in command-line order (repeated --set, and any option that stands for a
// key): later ones win, as they were typed.
using KeyValues = std::vector<std::pair<std::string, std::string>>;
// Adds a repeatable option whose every occurrence appends (key_for_option or the value's key, value).
// With an empty `key`, each value must be "section.key=value"; otherwise the value is assigned to `key`.
CLI::Option* add_key_option(CLI::App& app, const std::string& name, KeyValues& out, const std::string& key,
                            const std::string& help);

// A program's configuration options: --config FILE and repeated --set (and the options that stand for a
// key, recorded into `sets` where they stand). `file_help` says what the file holds, `lister` which
// command lists the keys.
struct ConfigOptions {
  std::string file;
  KeyValues sets;  // ("section.key", "value")
};
void add_config_options(CLI::App& app, ConfigOptions& options,
                        const std::string& file_help = "YAML file with sections data, sampling, model, train, mesh, eval",
                        const std::string& lister = "dnmap map --print-config");
// `config` with the file, then the keys in the order given (dnmap/config_table.hpp: every error names
// the key, and the file and line).
template <class C>
void apply_config_options(const ConfigTable<C>& table, C& config, const ConfigOptions& options) {
  if (!options.file.empty()) table.apply_file(config, options.file);
  for (const auto& [key, value] : options.sets) table.set(config, key, value);
}

// --print-config [--format yaml|markdown]
struct PrintConfig {
  bool print = false;
  std::string format = "yaml";
};
void add_print_config(CLI::App& app, PrintConfig& options);
template <class C>
std::string print_config(const ConfigTable<C>& table, const C& config, const PrintConfig& options) {
  return options.format == "markdown" ? markdown_key_table(table.markdown_keys(config)) : table.to_yaml(config);
}

}  // namespace dnmap::cli
