#pragma once
// `dnmap bench quality`: the paper's Table 1 (quality and storage of every method and bit width on one
// sequence, against a ground-truth mesh) and Table 3 (F-score along training, it/s of the basic and the
// efficient Eq. 14 path), written as Markdown, JSON and an SVG plot of F-score against storage.
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "dnmap/baked_map.hpp"
#include "dnmap/sim/city.hpp"
#include "dnmap/sim/lidar_sim.hpp"
#include "dnmap/metrics.hpp"
#include "dnmap/model_config.hpp"
#include "dnmap/sim/trajectory.hpp"

namespace dnmap::bench {

// One method at one bit width, labelled "<mode>-<bits>" ("shine" has no bit width).
struct QualityMethod {
  FeatureMode mode = FeatureMode::kDnmap;
  int bits = 0;  // 0 for shine
  std::string label() const;
};

// Rows of Table 1 in the paper's order: vq 4/6/8, dnmap-discrete 4/6/8, shine, dnmap 4/6/8.
std::vector<QualityMethod> table1_methods();
// Rows of Table 3: shine, dnmap 8, then vq, decomposition-naive and dnmap-discrete at 4/6/8.
std::vector<QualityMethod> ablation_methods();
// The methods of `all` picked by a comma list of labels ("vq-4") or mode names ("vq": all its widths);
// an empty list picks all. Throws dnmap::Error naming a token that matches no method of `known`.
std::vector<QualityMethod> select_methods(const std::vector<QualityMethod>& all, const std::string& list,
                                          const std::vector<QualityMethod>& known);

struct QualityOptions {
  std::filesystem::path data;          // KITTI-layout sequence; empty: simulate one into out/sim/robot_0
  std::filesystem::path gt;            // ground-truth mesh; empty: data/../gt_observed.ply
  std::filesystem::path out;           // quality.md, quality.json, quality.svg
  int iterations = 20000;              // Table 1 schedule (the paper's)
  int ablation_iterations = 5000;      // Table 3 schedule (paper: 50000); 0 skips the ablation
  int ablation_every = 1000;           // F-score every K iterations (paper: 10000)
  int speed_iterations = 100;          // timed steps for the it/s of each path
  std::string methods;                 // comma list, see select_methods
  std::string ablation_methods;        // the same for Table 3; empty: `methods`
  std::vector<std::string> overrides;  // "section.key=value" on top of the pipeline defaults
  // The sequence simulated when `data` is empty.
  CityConfig city;
  TrajectoryConfig route;  // robot 0 is mapped
  LidarConfig lidar;
  std::function<void(const std::string&)> log;  // a line per finished method or checkpoint (optional)
  // Training progress of the run under way: its name ("table1 dnmap-8", "ablation shine"), steps done, of
  // total (optional; called after every step, so it must be cheap: see cli::ProgressBar).
  std::function<void(const std::string&, long, long)> progress;
};

struct QualityRow {
  QualityMethod method;
  Metrics metrics;
  StorageBreakdown storage;
  double train_seconds = 0, total_seconds = 0;  // total: prepare + train + mesh
  size_t triangles = 0;
};

struct AblationRow {
  QualityMethod method;
  std::vector<int> checkpoints;                       // iterations at which the map was meshed and evaluated
  std::vector<Metrics> metrics;                       // one per checkpoint
  double it_per_s_basic = 0, it_per_s_efficient = 0;  // speed_iterations timed steps each
  double it_per_s_training = 0;                       // the checkpointed run (efficient path)
};

struct QualityReport {
  std::string data, gt;
  int iterations = 0, ablation_iterations = 0, ablation_every = 0;
  std::vector<QualityRow> table1;
  std::vector<AblationRow> ablation;
};

// Runs every selected method and writes out/quality.md, out/quality.json and out/quality.svg.
// Throws dnmap::Error on bad options, a bad override or unreadable data.
QualityReport run_quality_bench(const QualityOptions& options);

std::string to_markdown(const QualityReport& report);
std::string to_json(const QualityReport& report);

}  // namespace dnmap::bench
