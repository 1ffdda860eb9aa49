// dnmap map: posed scans -> trained map (OUT/map.dnm) and mesh (OUT/mesh.ply), optionally evaluated
// against held-out frames.
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <optional>

#include "cli_config.hpp"
#include <nlohmann/json.hpp>

#include "commands.hpp"
#include "dnmap/mapping.hpp"
#include "progress.hpp"
#include "storage_report.hpp"

namespace dnmap::cli {

namespace {

constexpr const char* kMapHelp =
    "usage: dnmap map --data DIR --out OUT [options]\n"
    "\n"
    "Maps the posed scans in DIR (KITTI odometry layout, or PCD/PLY scans with poses.txt / poses.csv) and\n"
    "writes OUT/map.dnm (the baked map) and OUT/mesh.ply. With --holdout K, frames i % K == K - 1 are left\n"
    "out of training and the mesh is evaluated against them (OUT/eval.json).\n"
    "\n"
    "  --data DIR             posed scans\n"
    "  --out OUT              output folder (created)\n"
    "  --holdout K            hold out every K-th frame for evaluation (same as --set data.holdout=K)\n"
    "  --shared-in FILE       start from this shared model (decoder + component sets; frozen with\n"
    "                         --set train.freeze_shared=true)\n"
    "  --shared-out FILE      also write the trained shared model (for dnmap-server's server.model_file)\n"
    "  --print-config         print the effective configuration as YAML and exit\n"
    "  --quiet                no progress output\n"
    "  --json                 print a JSON summary on stdout\n";

}  // namespace

int cmd_map(int argc, const char* const* argv) {
  const Args args(argc, argv, with_config_options({"data", "out", "holdout", "shared-in", "shared-out"}),
                  {"print-config", "quiet", "json", "help"});
  if (args.flag("help")) {
    std::cout << kMapHelp << kConfigHelp;
    return kExitOk;
  }
  PipelineConfig config = config_from_args(args);
  if (args.has("holdout")) {
    set_config_value(config, "data.holdout", args.require("holdout"));
    config.validate();
  }
  if (args.flag("print-config")) {
    std::cout << to_yaml(config);
    return kExitOk;
  }
  if (!args.positional().empty())
    throw Error("unexpected argument '" + args.positional()[0] + "' (see --help)");
  const std::filesystem::path out = args.require("out");
  const Dataset dataset = Dataset::open(args.require("data"), config.dataset_options());
  std::filesystem::create_directories(out);

  const bool quiet = args.flag("quiet");
  ProgressBar frames("prepare", static_cast<long>(dataset.size()), !quiet);
  ProgressBar steps("train", config.train.iterations, !quiet);
  MappingCallbacks cb;
  cb.frame = [&](std::size_t done, std::size_t) { frames.update(static_cast<long>(done)); };
  cb.stage = [&](const std::string& name) {
    if (name == "train") frames.finish();
    if (!quiet && name != "prepare" && name != "train") std::fprintf(stderr, "%s...\n", name.c_str());
  };
  char status[96] = "";
  cb.step = [&](const TrainStats& s) {
    std::snprintf(status, sizeof(status), "loss %.4f (sdf %.4f eik %.4f)", s.loss, s.sdf_loss,
                  s.eikonal_loss);
    steps.update(s.iteration, status);
    if (s.iteration == config.train.iterations) steps.finish(status);
  };
  std::optional<SharedModel> shared_in;
  if (args.has("shared-in")) shared_in = load_shared_model(args.require("shared-in"));
  const MappingResult r = run_mapping(dataset, config, cb, shared_in ? &*shared_in : nullptr);

  save_map(out / "map.dnm", r.map);
  write_ply(out / "mesh.ply", r.mesh);
  if (args.has("shared-out")) save_shared_model(args.require("shared-out"), r.shared);
  const StorageBreakdown st = storage(r.map);

  // With --json, stdout carries the JSON object alone; the human summary goes to stderr.
  const bool json = args.flag("json");
  std::ostream& human = json ? std::cerr : std::cout;
  FILE* const human_file = json ? stderr : stdout;
  human << "frames      " << r.data.training_frames << " trained, " << r.data.holdout_frames
            << " held out (" << r.data.dropped_nonfinite << " non-finite points dropped)\n"
            << "samples     "
            << r.data.rays *
                   static_cast<std::size_t>(config.sampling.surface_samples + config.sampling.free_samples)
            << " from " << r.data.rays << " rays\n";
  human.flush();
  std::fprintf(human_file, "time        prepare %.1f s, train %.1f s (%.1f it/s), bake %.1f s, mesh %.1f s, eval %.1f s\n",
              r.prepare_seconds, r.train_seconds,
              r.train_seconds > 0 ? config.train.iterations / r.train_seconds : 0.0, r.bake_seconds,
              r.mesh_seconds, r.eval_seconds);
  std::fprintf(human_file, "final loss  %.5f\nmesh        %zu vertices, %zu triangles -> %s\n", r.last.loss,
              r.mesh.vertices.size(), r.mesh.triangles.size(), (out / "mesh.ply").c_str());
  human << storage_table(st) << "map         " << (out / "map.dnm").string() << "\n";
  if (r.holdout) {
    human << "held-out frames:\n" << to_table(*r.holdout);
    std::ofstream(out / "eval.json") << to_json(*r.holdout) << "\n";
  }
  if (json) {
    const nlohmann::ordered_json out_json = {
        {"training_frames", r.data.training_frames},
        {"holdout_frames", r.data.holdout_frames},
        {"rays", r.data.rays},
        {"iterations", config.train.iterations},
        {"final_loss", r.last.loss},
        {"prepare_s", r.prepare_seconds},
        {"train_s", r.train_seconds},
        {"bake_s", r.bake_seconds},
        {"mesh_s", r.mesh_seconds},
        {"eval_s", r.eval_seconds},
        {"triangles", r.mesh.triangles.size()},
        {"storage", storage_json(st)},
        {"holdout", r.holdout ? nlohmann::ordered_json::parse(to_json(*r.holdout)) : nlohmann::ordered_json()}};
    std::cout << out_json.dump() << "\n";
  }
  return kExitOk;
}

}  // namespace dnmap::cli
