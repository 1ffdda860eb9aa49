// dnmap: the offline tool (map, mesh, eval, info, sim, bench). Dispatches to one function per subcommand.
#include <cstring>
#include <exception>
#include <iostream>

#include "commands.hpp"
#include "dnmap/types.hpp"

namespace dnmap::cli {

int cmd_eval(int argc, const char* const* argv);
int cmd_map(int argc, const char* const* argv);
int cmd_mesh(int argc, const char* const* argv);
int cmd_info(int argc, const char* const* argv);
int cmd_sim(int argc, const char* const* argv);

int cmd_version(int, const char* const*) {
  std::cout << "dnmap 0.1.0\n";
  return kExitOk;
}

const std::vector<Command>& commands() {
  static const std::vector<Command> table = {
      {"map",
       "map posed scans: train, bake, save OUT/map.dnm and OUT/mesh.ply (and evaluate held-out frames)",
       cmd_map},
      {"eval", "compare a mesh to a ground-truth mesh or held-out scans (accuracy, completion, F-score)",
       cmd_eval},
      {"mesh", "extract a PLY mesh from a model file (--resolution, --box)", cmd_mesh},
      {"info", "what a model file holds and its storage (paper's Rep./Total, own bytes)", cmd_info},
      {"sim", "simulate LiDAR robots in a procedural city or a mesh; write KITTI sequences and ground truth",
       cmd_sim},
      {"version", "print the version", cmd_version},
      {"bench", "benchmarks: bench train | query | quality (paper Tables 1 and 3)", cmd_bench},
  };
  return table;
}

}  // namespace dnmap::cli

namespace {

void usage() {
  std::cout << "usage: dnmap <command> [options]   (dnmap <command> --help for its options)\n\ncommands:\n";
  for (const auto& c : dnmap::cli::commands()) std::cout << "  " << c.name << "\t" << c.summary << "\n";
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2 || !std::strcmp(argv[1], "--help") || !std::strcmp(argv[1], "-h")) {
    usage();
    return argc < 2 ? dnmap::cli::kExitUsage : dnmap::cli::kExitOk;
  }
  for (const auto& c : dnmap::cli::commands()) {
    if (std::strcmp(argv[1], c.name) != 0) continue;
    try {
      return c.run(argc - 2, argv + 2);
    } catch (const dnmap::Error& e) {
      std::cerr << "dnmap " << c.name << ": error: " << e.what() << "\n";
      return dnmap::cli::kExitUsage;
    } catch (const std::exception& e) {
      std::cerr << "dnmap " << c.name << ": internal error: " << e.what() << "\n";
      return dnmap::cli::kExitFailed;
    }
  }
  std::cerr << "dnmap: unknown command '" << argv[1] << "'\n";
  usage();
  return dnmap::cli::kExitUsage;
}
