// dnmap: the offline tool (map, mesh, eval, info, sim, bench). One CLI11 subcommand per file.
#include <iostream>

#include "commands.hpp"

int main(int argc, char** argv) {
  using namespace dnmap::cli;
  CLI::App app{
      "DNMap offline tool: map posed scans, mesh and evaluate maps, simulate LiDAR robots, benchmark."};
  setup_app(app, "dnmap");
  Action action;
  add_map_command(app, action);
  add_eval_command(app, action);
  add_mesh_command(app, action);
  add_info_command(app, action);
  add_sim_command(app, action);
  add_bench_command(app, action);
  auto* version_cmd = app.add_subcommand("version", "print the version (as --version)");
  on_selected(*version_cmd, action, [] {
    std::cout << "dnmap " << version() << "\n";
    return kExitOk;
  });
  app.require_subcommand(1);
  return run_app(app, argc, argv, [&] { return action(); });
}
