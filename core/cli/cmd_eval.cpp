// dnmap eval: a predicted mesh against a ground-truth mesh or held-out scans (SHINE's protocol).
#include <algorithm>
#include <cstdio>
#include <string>
#include <vector>
#include <iostream>

#include "cli_config.hpp"
#include "commands.hpp"
#include "dnmap/mapping.hpp"
#include "dnmap/metrics.hpp"

namespace dnmap::cli {

namespace {

constexpr const char* kEvalHelp =
    "usage: dnmap eval MESH (--gt GT_MESH | --gt-scans DIR [--holdout K]) [options]\n"
    "\n"
    "Compares MESH (PLY/OBJ) to the ground truth: a mesh (cropped to its bounds, both sampled; recall and\n"
    "completion are broken down by the ground truth's orientation: horizontal, vertical, other), or the\n"
    "preprocessed points of posed scans in DIR (KITTI layout or PCD/PLY + poses; with --holdout K only the\n"
    "frames i % K == K - 1, the ones `dnmap map --holdout K` left out).\n"
    "\n"
    "  --gt FILE              ground-truth mesh\n"
    "  --gt-scans DIR         ground-truth scans\n"
    "  --holdout K            use only the held-out frames of DIR\n"
    "  --poses DIR[,DIR...]   posed sequences (KITTI layout, e.g. each robot_<k> of `dnmap sim`): recall and\n"
    "                         completion are also broken down by distance to the nearest sensor position\n"
    "  --json                 print one JSON object instead of a table\n"
    "  --min-fscore F         exit 1 when the F-score is below F (0..1)\n";

}  // namespace

int cmd_eval(int argc, const char* const* argv) {
  const Args args(argc, argv, with_config_options({"gt", "gt-scans", "holdout", "min-fscore", "poses"}),
                  {"json", "help"});
  if (args.flag("help")) {
    std::cout << kEvalHelp << kConfigHelp;
    return kExitOk;
  }
  if (args.positional().size() != 1) {
    std::cerr << kEvalHelp;
    return kExitUsage;
  }
  if (args.has("gt") == args.has("gt-scans")) throw Error("give exactly one of --gt and --gt-scans");
  PipelineConfig config = config_from_args(args);
  if (args.has("holdout")) config.data.holdout = static_cast<int>(args.get_int("holdout", 0));
  config.validate();
  const TriangleMesh pred = read_mesh(args.positional()[0]);
  std::vector<Vec3f> sensors;
  if (args.has("poses")) {
    const std::string list = args.require("poses");
    for (size_t at = 0; at <= list.size();) {
      const size_t comma = std::min(list.find(',', at), list.size());
      if (comma > at) {
        const Dataset seq = Dataset::open(list.substr(at, comma - at));
        for (size_t i = 0; i < seq.size(); ++i) sensors.push_back(seq.pose(i).translation().cast<float>());
      }
      at = comma + 1;
    }
    if (sensors.empty()) throw Error("--poses: no sensor poses in " + list);
  }
  Metrics m;
  if (args.has("gt")) {
    m = evaluate_mesh(pred, read_mesh(args.require("gt")), config.eval, sensors);
  } else {
    const Dataset ds = Dataset::open(args.require("gt-scans"), config.dataset_options());
    const auto gt = collect_points(ds, config, config.data.holdout > 1);
    m = evaluate_mesh_against_points(pred, gt, config.eval, sensors);
  }
  if (args.flag("json"))
    std::cout << to_json(m) << "\n";
  else
    std::cout << to_table(m);
  const double min_f = args.get_double("min-fscore", 0.0);
  return m.f_score < min_f ? kExitFailed : kExitOk;
}

}  // namespace dnmap::cli
