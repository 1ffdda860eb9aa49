// dnmap eval: a predicted mesh against a ground-truth mesh or held-out scans (SHINE's protocol).
#include <algorithm>
#include <cstdio>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "cli_config.hpp"
#include "commands.hpp"
#include "dnmap/mapping.hpp"
#include "dnmap/metrics.hpp"

namespace dnmap::cli {

namespace {

struct EvalOptions {
  std::string mesh, gt, gt_scans, poses;
  int holdout = -1;
  double min_fscore = 0.0;
  bool json = false;
  ConfigOptions config;
};

int run_eval(const EvalOptions& o) {
  if (o.gt.empty() == o.gt_scans.empty()) throw Error("give exactly one of --gt and --gt-scans");
  PipelineConfig config = config_from_options(o.config);
  if (o.holdout >= 0) config.data.holdout = o.holdout;
  config.validate();
  const TriangleMesh pred = read_mesh(o.mesh);
  std::vector<Vec3f> sensors;
  if (!o.poses.empty()) {
    const std::string& list = o.poses;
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
  if (!o.gt.empty()) {
    m = evaluate_mesh(pred, read_mesh(o.gt), config.eval, sensors);
  } else {
    const Dataset ds = Dataset::open(o.gt_scans, config.dataset_options());
    const auto gt = collect_points(ds, config, config.data.holdout > 1);
    m = evaluate_mesh_against_points(pred, gt, config.eval, sensors);
  }
  if (o.json)
    std::cout << to_json(m) << "\n";
  else
    std::cout << to_table(m);
  return m.f_score < o.min_fscore ? kExitFailed : kExitOk;
}

}  // namespace

void add_eval_command(CLI::App& app, Action& action) {
  auto o = std::make_shared<EvalOptions>();
  auto* sub = app.add_subcommand(
      "eval", "compare a mesh to a ground-truth mesh or held-out scans (accuracy, completion, F-score)");
  sub->footer(
      "Compares MESH (PLY/OBJ) to the ground truth: a mesh (cropped to its bounds, both sampled; recall and\n"
      "completion are broken down by the ground truth's orientation: horizontal, vertical, other), or the\n"
      "preprocessed points of posed scans in DIR (KITTI layout or PCD/PLY + poses; with --holdout K only "
      "the\n"
      "frames i % K == K - 1, the ones `dnmap map --holdout K` left out).");
  sub->add_option("mesh", o->mesh, "the predicted mesh (PLY/OBJ)")->required()->type_name("MESH");
  sub->add_option("-g,--gt", o->gt, "ground-truth mesh")->type_name("FILE");
  sub->add_option("--gt-scans", o->gt_scans, "ground-truth scans")->type_name("DIR");
  sub->add_option("--holdout", o->holdout, "use only the held-out frames of DIR")
      ->type_name("K")
      ->check(CLI::Range(0, 1000000))
      ->default_str("");  // the sentinel is not a value to show
  sub->add_option("--poses", o->poses,
                  "posed sequences (KITTI layout, e.g. each robot_<k> of `dnmap sim`): recall and completion "
                  "are also broken down by distance to the nearest sensor position")
      ->type_name("DIR[,DIR...]");
  sub->add_flag("--json", o->json, "print one JSON object instead of a table");
  sub->add_option("--min-fscore", o->min_fscore, "exit 1 when the F-score is below F")
      ->type_name("F")
      ->check(CLI::Range(0.0, 1.0));
  add_config_options(*sub, o->config);
  on_selected(*sub, action, [o] { return run_eval(*o); });
}

}  // namespace dnmap::cli
