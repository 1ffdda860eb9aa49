#include "quality_bench.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <map>
#include <sstream>
#include <nlohmann/json.hpp>

#include "dnmap/config.hpp"
#include "dnmap/mapping.hpp"
#include "dnmap/mesher.hpp"
#include "dnmap/sim/bvh.hpp"
#include "dnmap/sim/kitti_writer.hpp"
#include "dnmap/sim/observed_surface.hpp"
#include "svg_plot.hpp"

namespace dnmap::bench {

namespace fs = std::filesystem;

namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

std::string format(const char* fmt, double v) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), fmt, v);
  return buf;
}

double kb(size_t bytes) {
  return bytes / 1000.0;
}

// A JSON string literal (escaped by nlohmann-json; bytes that are not UTF-8 become U+FFFD).
std::string json_string(const std::string& text) {
  return nlohmann::json(text).dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
}

// JSON has no NaN or infinity: such a value (a failed evaluation) is written as null.
std::string json_number(double v, const char* fmt = "%.6g") {
  return std::isfinite(v) ? format(fmt, v) : "null";
}

void log_line(const QualityOptions& o, const std::string& line) {
  if (o.log) o.log(line);
}

// Simulates robot 0 of o.route through o.city into dir/robot_0 and writes dir/gt_mesh.ply and
// dir/gt_observed.ply (the surface near returns within `observed_range`, as `dnmap sim` does).
fs::path simulate(const QualityOptions& o, const fs::path& dir, double observed_range) {
  const City city = generate_city(o.city);
  const Bvh bvh(city.mesh);
  TrajectoryConfig route = o.route;
  route.robots = 1;
  route.validate();
  const std::vector<Trajectory> drives = street_trajectories(city.streets, route);
  LidarConfig lidar = o.lidar;
  lidar.validate();
  const LidarSimulator sensor(bvh, lidar);
  const float observed_sq = static_cast<float>(observed_range * observed_range);
  ObservedSurface seen(city.mesh);
  KittiWriter writer(dir / "robot_0");
  const Trajectory& drive = drives.at(0);
  for (size_t i = 0; i < drive.poses().size(); ++i) {
    const LidarScan scan = sensor.scan(drive.poses()[i], i);
    for (size_t p = 0; p < scan.points.size(); ++p) {
      const LidarPoint& q = scan.points[p];
      if (q.x * q.x + q.y * q.y + q.z * q.z <= observed_sq) seen.add(scan.surface[p], scan.triangle[p]);
    }
    writer.add(scan.points, drive.poses()[i], drive.times()[i]);
  }
  writer.close();
  write_ply(dir / "gt_mesh.ply", city.mesh);
  write_ply(dir / "gt_observed.ply", seen.extract());
  return dir / "robot_0";
}

PipelineConfig base_config(const QualityOptions& o) {
  PipelineConfig config;
  config.train.iterations = o.iterations;
  for (const std::string& s : o.overrides) apply_override(config, s);
  config.validate();
  return config;
}

PipelineConfig method_config(const PipelineConfig& base, const QualityMethod& m) {
  PipelineConfig c = base;
  c.model.mode = m.mode;
  if (m.bits > 0) c.model.bits = m.bits;
  c.validate();
  return c;
}

// Steps per second of `steps` timed training steps on a fresh map (after a short warm-up, which
// first-touches the optimiser state).
double training_speed(const ModelConfig& model, const TrainConfig& train, const PreparedData& data,
                      int steps) {
  NeuralMap map(model);
  map.allocate(data.surface_points);
  Trainer trainer(map, train);
  trainer.set_samples(data.samples);
  trainer.train(3);
  const auto t0 = Clock::now();
  trainer.train(steps);
  return steps / std::max(seconds_since(t0), 1e-9);
}

AblationRow run_ablation(const QualityMethod& m, const PipelineConfig& base, const PreparedData& data,
                         const TriangleMesh& gt, const QualityOptions& o) {
  AblationRow row;
  row.method = m;
  PipelineConfig config = method_config(base, m);
  config.train.iterations = o.ablation_iterations;
  ModelConfig model = config.model;
  model.efficient = true;  // Eq. 14
  NeuralMap map(model);
  map.allocate(data.surface_points);
  Trainer trainer(map, config.train);
  trainer.set_samples(data.samples);
  double train_s = 0;
  while (trainer.iteration() < o.ablation_iterations) {
    const int n = std::min(o.ablation_every, o.ablation_iterations - trainer.iteration());
    const auto t0 = Clock::now();
    trainer.train(n);
    train_s += seconds_since(t0);
    if (o.progress) o.progress("ablation " + m.label(), trainer.iteration(), o.ablation_iterations);
    const Metrics mt = evaluate_mesh(extract_mesh(map, config.mesh), gt, config.eval);
    row.checkpoints.push_back(trainer.iteration());
    row.metrics.push_back(mt);
    log_line(o, "ablation " + m.label() + " @" + std::to_string(trainer.iteration()) + ": F-score " +
                    format("%.2f", 100 * mt.f_score) + " %");
  }
  row.it_per_s_training = o.ablation_iterations / std::max(train_s, 1e-9);
  // Both paths timed back to back on fresh maps, so that a change of machine load between the long run
  // and the timing does not favour one of them.
  row.it_per_s_efficient = training_speed(model, config.train, data, o.speed_iterations);
  model.efficient = false;  // the basic path: compose every corner, then interpolate
  row.it_per_s_basic = training_speed(model, config.train, data, o.speed_iterations);
  return row;
}

}  // namespace

std::string QualityMethod::label() const {
  const std::string name = feature_mode_name(mode);
  return bits > 0 ? name + "-" + std::to_string(bits) : name;
}

std::vector<QualityMethod> table1_methods() {
  std::vector<QualityMethod> out;
  for (FeatureMode mode : {FeatureMode::kVq, FeatureMode::kDnmapDiscrete})
    for (int b : {4, 6, 8}) out.push_back({mode, b});
  out.push_back({FeatureMode::kShine, 0});
  for (int b : {4, 6, 8}) out.push_back({FeatureMode::kDnmap, b});
  return out;
}

std::vector<QualityMethod> ablation_methods() {
  std::vector<QualityMethod> out = {{FeatureMode::kShine, 0}, {FeatureMode::kDnmap, 8}};
  for (FeatureMode mode : {FeatureMode::kVq, FeatureMode::kDecompositionNaive, FeatureMode::kDnmapDiscrete})
    for (int b : {4, 6, 8}) out.push_back({mode, b});
  return out;
}

std::vector<QualityMethod> select_methods(const std::vector<QualityMethod>& all, const std::string& list,
                                          const std::vector<QualityMethod>& known) {
  if (list.empty()) return all;
  std::vector<std::string> tokens;
  std::stringstream ss(list);
  for (std::string t; std::getline(ss, t, ',');)
    if (!t.empty()) tokens.push_back(t);
  if (tokens.empty()) throw Error("--methods: empty list");
  auto matches = [](const QualityMethod& m, const std::string& t) {
    return m.label() == t || feature_mode_name(m.mode) == t;
  };
  for (const std::string& t : tokens) {
    if (std::none_of(known.begin(), known.end(), [&](const QualityMethod& m) { return matches(m, t); })) {
      std::string allowed;
      for (const auto& m : known) allowed += (allowed.empty() ? "" : ", ") + m.label();
      throw Error("--methods: unknown method '" + t + "' (allowed: a mode name or one of " + allowed + ")");
    }
  }
  std::vector<QualityMethod> out;
  for (const auto& m : all)
    if (std::any_of(tokens.begin(), tokens.end(), [&](const std::string& t) { return matches(m, t); }))
      out.push_back(m);
  return out;
}

QualityReport run_quality_bench(const QualityOptions& o) {
  if (o.out.empty()) throw Error("--out is required");
  if (o.iterations < 1) throw Error("--iterations must be >= 1");
  if (o.ablation_iterations < 0) throw Error("--ablation-iterations must be >= 0");
  if (o.ablation_every < 1) throw Error("--ablation-every must be >= 1");
  if (o.speed_iterations < 1) throw Error("--speed-iterations must be >= 1");
  std::vector<QualityMethod> known = table1_methods();
  for (const auto& m : ablation_methods())
    if (std::none_of(known.begin(), known.end(), [&](const auto& k) { return k.label() == m.label(); }))
      known.push_back(m);
  const auto table1 = select_methods(table1_methods(), o.methods, known);
  const auto ablation =
      o.ablation_iterations > 0
          ? select_methods(ablation_methods(), o.ablation_methods.empty() ? o.methods : o.ablation_methods,
                           known)
          : std::vector<QualityMethod>{};
  const PipelineConfig base = base_config(o);

  std::error_code ec;
  fs::create_directories(o.out, ec);
  if (ec) throw Error("cannot create '" + o.out.string() + "': " + ec.message());
  fs::path data = o.data;
  if (data.empty()) {
    log_line(o, "simulating a sequence into " + (o.out / "sim").string());
    data = simulate(o, o.out / "sim", base.data.preprocess.max_range);
  }
  const fs::path gt_path = o.gt.empty() ? data.parent_path() / "gt_observed.ply" : o.gt;
  const TriangleMesh gt = read_mesh(gt_path);
  if (gt.empty()) throw Error(gt_path.string() + ": the ground-truth mesh has no triangles");
  const Dataset dataset = Dataset::open(data, base.dataset_options());
  std::vector<Vec3f> sensors;  // recall by range to the nearest sensor position
  for (size_t i = 0; i < dataset.size(); ++i) sensors.push_back(dataset.pose(i).translation().cast<float>());

  QualityReport report;
  report.data = data.string();
  report.gt = gt_path.string();
  report.iterations = base.train.iterations;
  report.ablation_iterations = o.ablation_iterations;
  report.ablation_every = o.ablation_every;
  for (const QualityMethod& m : table1) {
    const PipelineConfig config = method_config(base, m);
    MappingCallbacks cb;
    if (o.progress) {
      const std::string name = "table1 " + m.label();
      const long total = config.train.iterations;
      cb.step = [&o, name, total](const TrainStats& s) { o.progress(name, s.iteration, total); };
    }
    const MappingResult r = run_mapping(dataset, config, cb);
    QualityRow row;
    row.method = m;
    row.storage = storage(r.map);
    row.metrics = evaluate_mesh(r.mesh, gt, config.eval, sensors);
    row.train_seconds = r.train_seconds;
    row.total_seconds = r.prepare_seconds + r.train_seconds + r.mesh_seconds;
    row.triangles = r.mesh.triangles.size();
    log_line(o, m.label() + ": F-score " + format("%.2f", 100 * row.metrics.f_score) + " %, C-l1 " +
                    format("%.2f", 100 * row.metrics.chamfer_l1) + " cm, rep " +
                    format("%.1f", kb(row.storage.rep_bytes)) + " kB, train " +
                    format("%.1f", r.train_seconds) + " s");
    report.table1.push_back(row);
  }
  if (!ablation.empty()) {
    const PreparedData prepared = prepare_data(dataset, base);
    for (const QualityMethod& m : ablation) report.ablation.push_back(run_ablation(m, base, prepared, gt, o));
  }

  std::ofstream(o.out / "quality.md") << to_markdown(report);
  std::ofstream(o.out / "quality.json") << to_json(report);
  if (!report.table1.empty()) {
    std::map<FeatureMode, PlotSeries> by_mode;  // one series per method family, ordered by bits
    for (const QualityRow& r : report.table1) {
      PlotSeries& s = by_mode[r.method.mode];
      s.label = feature_mode_name(r.method.mode);
      s.x.push_back(kb(r.storage.rep_bytes));
      s.y.push_back(100 * r.metrics.f_score);
      s.tags.push_back(r.method.bits > 0 ? std::to_string(r.method.bits) + " bit" : "");
    }
    std::vector<PlotSeries> series;
    for (auto& [mode, s] : by_mode) series.push_back(std::move(s));
    PlotOptions po;
    po.title =
        "F-score against representation storage (" + std::to_string(report.iterations) + " iterations)";
    po.x_label = "representation storage (kB, log)";
    po.y_label = "F-score (%)";
    po.log_x = true;
    write_svg_plot(o.out / "quality.svg", series, po);
  }
  for (const char* f : {"quality.md", "quality.json"})
    if (!fs::exists(o.out / f)) throw Error("failed writing '" + (o.out / f).string() + "'");
  return report;
}

std::string to_markdown(const QualityReport& r) {
  std::ostringstream md;
  md << "## Table 1: quality and storage (" << r.iterations << " iterations)\n\n"
     << "Data `" << r.data << "`, ground truth `" << r.gt
     << "`. kB = 1000 bytes; Rep = codes + component sets"
     << " + continuous / shine features, Total = Rep + octree (8 bytes per voxel), own = our .dnm file"
     << " (octree, decoder and all); time = training seconds.\n\n"
     << "| Method | Bits | Acc (cm) | Com (cm) | C-l1 (cm) | F-score (%) | Rep kB | Total kB | own kB | time "
        "(s) |\n"
     << "|---|---|---|---|---|---|---|---|---|---|\n";
  for (const QualityRow& q : r.table1) {
    const Metrics& m = q.metrics;
    md << "| " << feature_mode_name(q.method.mode) << " | "
       << (q.method.bits ? std::to_string(q.method.bits) : "-") << " | " << format("%.2f", 100 * m.accuracy)
       << " | " << format("%.2f", 100 * m.completion) << " | " << format("%.2f", 100 * m.chamfer_l1) << " | "
       << format("%.2f", 100 * m.f_score) << " | " << format("%.1f", kb(q.storage.rep_bytes)) << " | "
       << format("%.1f", kb(q.storage.total_bytes)) << " | " << format("%.1f", kb(q.storage.own_bytes))
       << " | " << format("%.1f", q.train_seconds) << " |\n";
  }
  if (!r.table1.empty() && !r.table1.front().metrics.by_orientation.empty()) {
    // Where the surface goes missing: recall per ground-truth orientation and per range to the sensor.
    const Metrics& first = r.table1.front().metrics;
    md << "\nRecall (%) by ground-truth orientation and by distance to the nearest sensor position (share of "
          "the ground truth in brackets):\n\n| Method | Bits |";
    for (const auto* slices : {&first.by_orientation, &first.by_range})
      for (const MetricsSlice& sl : *slices) md << " " << sl.name << " (" << format("%.0f", 100 * sl.share) << " %) |";
    md << "\n|---|---|";
    for (size_t i = 0; i < first.by_orientation.size() + first.by_range.size(); ++i) md << "---|";
    md << "\n";
    for (const QualityRow& q : r.table1) {
      md << "| " << feature_mode_name(q.method.mode) << " | " << (q.method.bits ? std::to_string(q.method.bits) : "-")
         << " |";
      for (const auto* slices : {&q.metrics.by_orientation, &q.metrics.by_range})
        for (const MetricsSlice& sl : *slices) md << " " << format("%.2f", 100 * sl.recall) << " |";
      md << "\n";
    }
  }
  if (!r.ablation.empty()) {
    md << "\n## Table 3: ablation (F-score (%) every " << r.ablation_every << " of " << r.ablation_iterations
       << " iterations; it/s of the basic and the efficient Eq. 14 path)\n\n| Method | Bits |";
    const std::vector<int>& cps = r.ablation.front().checkpoints;
    for (int c : cps) md << " F@" << c << " |";
    md << " it/s basic | it/s efficient |\n|---|---|";
    for (size_t i = 0; i < cps.size(); ++i) md << "---|";
    md << "---|---|\n";
    for (const AblationRow& a : r.ablation) {
      md << "| " << feature_mode_name(a.method.mode) << " | "
         << (a.method.bits ? std::to_string(a.method.bits) : "-") << " |";
      for (const Metrics& m : a.metrics) md << " " << format("%.2f", 100 * m.f_score) << " |";
      md << " " << format("%.1f", a.it_per_s_basic) << " | " << format("%.1f", a.it_per_s_efficient)
         << " |\n";
    }
  }
  return md.str();
}

std::string to_json(const QualityReport& r) {
  std::ostringstream js;
  js << "{\"bench\": \"quality\", \"data\": " << json_string(r.data) << ", \"gt\": " << json_string(r.gt)
     << ", \"iterations\": " << r.iterations << ",\n \"table1\": [";
  for (size_t i = 0; i < r.table1.size(); ++i) {
    const QualityRow& q = r.table1[i];
    const Metrics& m = q.metrics;
    js << (i ? ",\n  " : "\n  ") << "{\"method\": " << json_string(q.method.label())
       << ", \"mode\": " << json_string(feature_mode_name(q.method.mode)) << ", \"bits\": " << q.method.bits
       << ", \"acc_cm\": " << json_number(100 * m.accuracy)
       << ", \"com_cm\": " << json_number(100 * m.completion)
       << ", \"chamfer_l1_cm\": " << json_number(100 * m.chamfer_l1)
       << ", \"f_score_pct\": " << json_number(100 * m.f_score)
       << ", \"precision_pct\": " << json_number(100 * m.precision)
       << ", \"recall_pct\": " << json_number(100 * m.recall)
       << ", \"rep_kb\": " << json_number(kb(q.storage.rep_bytes))
       << ", \"total_kb\": " << json_number(kb(q.storage.total_bytes))
       << ", \"own_kb\": " << json_number(kb(q.storage.own_bytes)) << ", \"voxels\": " << q.storage.voxels
       << ", \"corners\": " << q.storage.corners << ", \"triangles\": " << q.triangles
       << ", \"train_s\": " << json_number(q.train_seconds, "%.3f")
       << ", \"time_s\": " << json_number(q.total_seconds, "%.3f")
       << ", \"it_per_s\": " << json_number(r.iterations / std::max(q.train_seconds, 1e-9), "%.2f")
       << ", \"metrics\": " << dnmap::to_json(m) << "}";
  }
  js << "],\n \"ablation\": {\"iterations\": " << r.ablation_iterations << ", \"every\": " << r.ablation_every
     << ", \"rows\": [";
  for (size_t i = 0; i < r.ablation.size(); ++i) {
    const AblationRow& a = r.ablation[i];
    js << (i ? ",\n  " : "\n  ") << "{\"method\": " << json_string(a.method.label())
       << ", \"mode\": " << json_string(feature_mode_name(a.method.mode)) << ", \"bits\": " << a.method.bits
       << ", \"checkpoints\": [";
    for (size_t k = 0; k < a.checkpoints.size(); ++k) js << (k ? ", " : "") << a.checkpoints[k];
    js << "], \"f_score_pct\": [";
    for (size_t k = 0; k < a.metrics.size(); ++k)
      js << (k ? ", " : "") << json_number(100 * a.metrics[k].f_score);
    js << "], \"chamfer_l1_cm\": [";
    for (size_t k = 0; k < a.metrics.size(); ++k)
      js << (k ? ", " : "") << json_number(100 * a.metrics[k].chamfer_l1);
    js << "], \"it_per_s_training\": " << json_number(a.it_per_s_training, "%.2f")
       << ", \"it_per_s_basic\": " << json_number(a.it_per_s_basic, "%.2f")
       << ", \"it_per_s_efficient\": " << json_number(a.it_per_s_efficient, "%.2f") << "}";
  }
  js << "]}}\n";
  return js.str();
}

}  // namespace dnmap::bench
