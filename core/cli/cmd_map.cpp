// dnmap map: posed scans -> trained map (OUT/map.dnm) and mesh (OUT/mesh.ply), optionally evaluated
// against held-out frames.
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <optional>

#include <nlohmann/json.hpp>
#include "cli_config.hpp"

#include "commands.hpp"
#include "dnmap/cli/progress.hpp"
#include "dnmap/mapping.hpp"
#include "storage_report.hpp"

namespace dnmap::cli {

namespace {

struct MapOptions {
  std::string data, out, shared_in, shared_out;
  int holdout = -1;  // -1: data.holdout from the configuration
  bool quiet = false, json = false;
  ConfigOptions config;
  PrintConfig print;
};

int run_map(const MapOptions& o) {
  PipelineConfig config = config_from_options(o.config);
  if (o.holdout >= 0) {
    set_config_value(config, "data.holdout", std::to_string(o.holdout));
    config.validate();
  }
  if (o.print.print) {
    std::cout << print_config(config, o.print);
    return kExitOk;
  }
  if (o.data.empty()) throw Error("missing required option --data (see --help)");
  if (o.out.empty()) throw Error("missing required option --out (see --help)");
  const std::filesystem::path out = o.out;
  const Dataset dataset = Dataset::open(o.data, config.dataset_options());
  std::filesystem::create_directories(out);

  const bool quiet = o.quiet;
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
  if (!o.shared_in.empty()) shared_in = load_shared_model(o.shared_in);
  const MappingResult r = run_mapping(dataset, config, cb, shared_in ? &*shared_in : nullptr);

  save_map(out / "map.dnm", r.map);
  write_ply(out / "mesh.ply", r.mesh);
  if (!o.shared_out.empty()) save_shared_model(o.shared_out, r.shared);
  const StorageBreakdown st = storage(r.map);

  // With --json, stdout carries the JSON object alone; the human summary goes to stderr.
  const bool json = o.json;
  std::ostream& human = json ? std::cerr : std::cout;
  FILE* const human_file = json ? stderr : stdout;
  human << "frames      " << r.data.training_frames << " trained, " << r.data.holdout_frames << " held out ("
        << r.data.dropped_nonfinite << " non-finite points dropped)\n"
        << "samples     "
        << r.data.rays *
               static_cast<std::size_t>(config.sampling.surface_samples + config.sampling.free_samples)
        << " from " << r.data.rays << " rays\n";
  human.flush();
  std::fprintf(
      human_file,
      "time        prepare %.1f s, train %.1f s (%.1f it/s), bake %.1f s, mesh %.1f s, eval %.1f s\n",
      r.prepare_seconds, r.train_seconds,
      r.train_seconds > 0 ? config.train.iterations / r.train_seconds : 0.0, r.bake_seconds, r.mesh_seconds,
      r.eval_seconds);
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
        {"holdout",
         r.holdout ? nlohmann::ordered_json::parse(to_json(*r.holdout)) : nlohmann::ordered_json()}};
    std::cout << out_json.dump() << "\n";
  }
  return kExitOk;
}

}  // namespace

void add_map_command(CLI::App& app, Action& action) {
  auto o = std::make_shared<MapOptions>();
  auto* sub = app.add_subcommand(
      "map",
      "map posed scans: train, bake, save OUT/map.dnm and OUT/mesh.ply (and evaluate held-out frames)");
  sub->footer(
      "Maps the posed scans in DIR (KITTI odometry layout, or PCD/PLY scans with poses.txt / poses.csv) and\n"
      "writes OUT/map.dnm (the baked map) and OUT/mesh.ply. With --holdout K, frames i % K == K - 1 are "
      "left\n"
      "out of training and the mesh is evaluated against them (OUT/eval.json).");
  sub->add_option("-d,--data", o->data, "posed scans (required)")->type_name("DIR");
  sub->add_option("-o,--out", o->out, "output folder, created (required)")->type_name("OUT");
  sub->add_option("--holdout", o->holdout,
                  "hold out every K-th frame for evaluation (as --set data.holdout=K)")
      ->type_name("K")
      ->check(CLI::Range(0, 1000000))
      ->default_str("");  // the sentinel is not a value to show
  sub->add_option("--shared-in", o->shared_in,
                  "start from this shared model (decoder + component sets; frozen with "
                  "--set train.freeze_shared=true)")
      ->type_name("FILE")
      ->check(CLI::ExistingFile);
  sub->add_option("--shared-out", o->shared_out,
                  "also write the trained shared model (for dnmap-server's server.model_file)")
      ->type_name("FILE");
  sub->add_flag("-q,--quiet", o->quiet, "no progress output");
  sub->add_flag("--json", o->json, "print a JSON summary on stdout (the human summary goes to stderr)");
  add_config_options(*sub, o->config);
  add_print_config(*sub, o->print);
  on_selected(*sub, action, [o] { return run_map(*o); });
}

}  // namespace dnmap::cli
