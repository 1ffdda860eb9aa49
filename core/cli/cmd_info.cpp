// dnmap info: what a model file holds and what it costs.
#include <cstdio>
#include <iostream>
#include <string>

#include "commands.hpp"
#include "dnmap/args.hpp"
#include "dnmap/baked_map.hpp"
#include "storage_report.hpp"

namespace dnmap::cli {

namespace {

constexpr const char* kInfoHelp =
    "usage: dnmap info MODEL.dnm [--json]\n"
    "\n"
    "Prints the map's configuration, its octree (voxels and corner rows per level) and its storage: the\n"
    "paper's Rep. (codes at B bits per corner, component sets, continuous floats) and Total (plus 8-byte\n"
    "Morton codes per voxel), beside the bytes of the file itself.\n"
    "\n"
    "  --json                 one JSON object (rep_kb, total_kb, own_kb, ...)\n";

}  // namespace

int cmd_info(int argc, const char* const* argv) {
  const Args args(argc, argv, {}, {"json", "help"});
  if (args.flag("help")) {
    std::cout << kInfoHelp;
    return kExitOk;
  }
  if (args.positional().size() != 1) {
    std::cerr << kInfoHelp;
    return kExitUsage;
  }
  const BakedMap map = load_map(args.positional()[0]);
  const ModelConfig& c = map.config();
  const FeatureOctree& tree = map.octree();
  const StorageBreakdown st = storage(map);
  if (args.flag("json")) {
    std::string levels = "[";
    for (int l = 0; l < tree.levels(); ++l) {
      char buf[160];
      std::snprintf(buf, sizeof(buf), "%s{\"voxel_size\": %g, \"voxels\": %zu, \"corners\": %zu}",
                    l ? ", " : "", tree.voxel_size(l), tree.num_voxels(l), tree.num_corners(l));
      levels += buf;
    }
    levels += "]";
    std::string storage_obj = storage_json(st);
    storage_obj.pop_back();  // splice the model fields into the storage object: one flat JSON object
    std::printf(
        "%s, \"mode\": \"%s\", \"bits\": %d, \"feature_dim\": %d, \"feature_levels\": %d, "
        "\"leaf_size\": %g, \"hidden_dim\": %d, \"sigma\": %g, \"levels\": %s}\n",
        storage_obj.c_str(), feature_mode_name(c.mode), c.bits, c.feature_dim, c.feature_levels, c.leaf_size,
        c.hidden_dim, c.sigma, levels.c_str());
    return kExitOk;
  }
  std::printf("model       %s, B = %d bits, D = %d, L = %d levels, leaf %g m, decoder %d-%d-%d-1, s = %g m\n",
              feature_mode_name(c.mode), c.bits, c.feature_dim, c.feature_levels, c.leaf_size, c.feature_dim,
              c.hidden_dim, c.hidden_dim, c.sigma);
  for (int l = 0; l < tree.levels(); ++l)
    std::printf("level %d     %5.2f m voxels: %zu voxels, %zu corners\n", l, tree.voxel_size(l),
                tree.num_voxels(l), tree.num_corners(l));
  std::cout << storage_table(st);
  return kExitOk;
}

}  // namespace dnmap::cli
