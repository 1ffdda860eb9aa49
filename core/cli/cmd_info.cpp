// dnmap info: what a model file holds and what it costs.
#include <cstdio>
#include <iostream>
#include <memory>
#include <string>

#include <nlohmann/json.hpp>

#include "commands.hpp"
#include "dnmap/baked_map.hpp"
#include "storage_report.hpp"

namespace dnmap::cli {

namespace {

int run_info(const std::string& file, bool json) {
  const BakedMap map = load_map(file);
  const ModelConfig& c = map.config();
  const FeatureOctree& tree = map.octree();
  const StorageBreakdown st = storage(map);
  if (json) {
    // One flat object: the storage fields, then the model's.
    nlohmann::ordered_json j = storage_json(st);
    j["mode"] = feature_mode_name(c.mode);
    j["bits"] = c.bits;
    j["feature_dim"] = c.feature_dim;
    j["feature_levels"] = c.feature_levels;
    j["leaf_size"] = c.leaf_size;
    j["hidden_dim"] = c.hidden_dim;
    j["sigma"] = c.sigma;
    j["levels"] = nlohmann::ordered_json::array();
    for (int l = 0; l < tree.levels(); ++l)
      j["levels"].push_back({{"voxel_size", tree.voxel_size(l)},
                             {"voxels", tree.num_voxels(l)},
                             {"corners", tree.num_corners(l)}});
    std::cout << j.dump() << "\n";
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

}  // namespace

void add_info_command(CLI::App& app, Action& action) {
  struct Options {
    std::string file;
    bool json = false;
  };
  auto o = std::make_shared<Options>();
  auto* sub =
      app.add_subcommand("info", "what a model file holds and its storage (paper's Rep./Total, own bytes)");
  sub->footer(
      "Prints the map's configuration, its octree (voxels and corner rows per level) and its storage: the\n"
      "paper's Rep. (codes at B bits per corner, component sets, continuous floats) and Total (plus 8-byte\n"
      "Morton codes per voxel), beside the bytes of the file itself.");
  sub->add_option("model", o->file, "the model file")->required()->type_name("MODEL.dnm");
  sub->add_flag("--json", o->json, "one JSON object (rep_kb, total_kb, own_kb, ...)");
  on_selected(*sub, action, [o] { return run_info(o->file, o->json); });
}

}  // namespace dnmap::cli
