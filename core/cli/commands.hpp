#pragma once
// The dnmap tool's subcommands. Each adds itself (its options and help) to the tool's CLI11 app and, when
// it is the one given, sets the action main() runs. Exit codes: 0 success, 1 the job ran and failed
// (e.g. a quality threshold), 2 bad usage or bad input (cli_app.hpp).
#include "dnmap/cli/cli_app.hpp"

namespace dnmap::cli {

void add_map_command(CLI::App& app, Action& action);
void add_eval_command(CLI::App& app, Action& action);
void add_mesh_command(CLI::App& app, Action& action);
void add_info_command(CLI::App& app, Action& action);
void add_sim_command(CLI::App& app, Action& action);
void add_bench_command(CLI::App& app, Action& action);  // core/bench/bench_engine.cpp

}  // namespace dnmap::cli
