// `dnmap bench train|query|deltas`: training and query throughput of the engine on a generated street
// scene, and the size of tile deltas between training stages.
// Prints one JSON object per run.
#include <omp.h>

#include <chrono>
#include <cstdio>
#include <ctime>
#include <fstream>
#include <iostream>
#include <memory>
#include <string>

#include "commands.hpp"
#include "dnmap/baked_map.hpp"
#include "dnmap/cli/progress.hpp"
#include "dnmap/tile_delta.hpp"
#include "dnmap/trainer.hpp"
#include "quality_bench.hpp"
#include "synthetic_scene.hpp"

namespace dnmap::cli {

namespace {

double peak_rss_mb() {
  std::ifstream status("/proc/self/status");
  std::string line;
  while (std::getline(status, line))
    if (line.rfind("VmHWM:", 0) == 0) return std::stod(line.substr(6)) / 1024.0;
  return 0.0;
}

// CPU seconds of the whole process (all threads): with other load on the machine, wall time overstates
// the cost, and samples per CPU-second shows what the code itself does.
double cpu_seconds() {
  timespec t;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

double load_average() {
  std::ifstream f("/proc/loadavg");
  double one = 0.0;
  f >> one;
  return one;
}

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// The engine benchmarks' options (each benchmark reads the ones its help lists).
struct EngineOptions {
  std::string method = "dnmap";
  int bits = 8, dim = 8, batch = 8192, threads = 0, iterations = 500, train_iterations = 200, repeats = 5;
  long long hits = 135000;
  double eikonal_weight = 0.1;
  bool trainable = false;
};

struct Street {
  SampleSet samples;
  std::vector<Vec3f> near;
};

// About 1.2e6 samples over a 120 m x 20 m street with 8 m walls (several hundred thousand corners).
Street make_street(size_t hits, uint64_t seed) {
  Street s;
  const auto h = synthetic::street_hits(60.0f, 10.0f, 8.0f, hits, seed);
  s.samples = synthetic::ray_samples(h, {}, seed + 1);
  s.near = synthetic::near_points(s.samples);
  return s;
}

// The street scene ready to train: its samples, a map allocated over their near-surface points and a
// trainer fed with them (the set-up every engine benchmark shares).
struct StreetRun {
  Street street;
  NeuralMap map;
  Trainer trainer;
  StreetRun(const EngineOptions& args, const ModelConfig& mc, const TrainConfig& tc, uint64_t seed)
      : street(make_street(static_cast<size_t>(args.hits), seed)),
        map(mc),
        trainer((map.allocate(street.near), map), tc) {
    trainer.set_samples(street.samples);
  }
};

ModelConfig model_config(const EngineOptions& args) {
  ModelConfig mc;
  mc.mode = parse_feature_mode(args.method);
  mc.bits = args.bits;
  mc.feature_dim = args.dim;
  mc.validate();
  return mc;
}

size_t total_corners(const NeuralMap& map) {
  size_t n = 0;
  for (int l = 0; l < map.config().feature_levels; ++l) n += map.num_corners(l);
  return n;
}

int bench_train(const EngineOptions& args) {
  const ModelConfig mc = model_config(args);
  TrainConfig tc;
  tc.batch = args.batch;
  tc.threads = args.threads;
  tc.eikonal_weight = static_cast<float>(args.eikonal_weight);
  tc.validate();
  // 500 steps: a mapping run is thousands, and train() ends by bringing every row's Adam state up to date
  // (a one-off pass over all rows that 100 steps would over-weight); it is inside the timed part.
  const int iterations = args.iterations;
  StreetRun run(args, mc, tc, 1);
  const Street& street = run.street;
  NeuralMap& map = run.map;
  Trainer& trainer = run.trainer;
  trainer.train(3);  // warm-up: first-touch allocation of optimiser state
  const auto t0 = std::chrono::steady_clock::now();
  const double c0 = cpu_seconds();
  const TrainStats stats = trainer.train(iterations);
  const double secs = seconds_since(t0), cpu = cpu_seconds() - c0;
  const int threads = tc.threads > 0 ? tc.threads : omp_get_max_threads();
  std::printf(
      "{\"bench\": \"train\", \"method\": \"%s\", \"bits\": %d, \"batch\": %d, \"threads\": %d, "
      "\"iterations\": %d, "
      "\"samples\": %zu, \"voxels_finest\": %zu, \"corners\": %zu, \"seconds\": %.3f, \"it_per_s\": %.2f, "
      "\"samples_per_s\": %.0f, \"cpu_ms_per_it\": %.2f, \"loss\": %.5f, \"peak_rss_mb\": %.1f, "
      "\"load_average\": %.2f}\n",
      feature_mode_name(mc.mode), mc.bits, tc.batch, threads, iterations, street.samples.size(),
      map.num_voxels(mc.feature_levels - 1), total_corners(map), secs, iterations / secs,
      iterations * static_cast<double>(tc.batch) / secs, 1e3 * cpu / iterations, stats.loss, peak_rss_mb(),
      load_average());
  return kExitOk;
}

int bench_query(const EngineOptions& args) {
  const ModelConfig mc = model_config(args);
  TrainConfig tc;
  tc.threads = args.threads;
  StreetRun run(args, mc, tc, 2);
  const Street& street = run.street;
  const NeuralMap& map = run.map;
  run.trainer.train(args.train_iterations);
  const BakedMap baked = bake(map);
  const SdfField& field = args.trainable ? static_cast<const SdfField&>(map) : baked;
  const std::vector<Vec3f>& pts = street.near;
  std::vector<float> sdf(pts.size());
  std::vector<Vec3f> grad(pts.size());
  std::vector<uint8_t> obs(pts.size());
  const int repeats = args.repeats;
  field.query(pts, sdf, obs);  // warm-up
  const double n = repeats * static_cast<double>(pts.size());
  auto t0 = std::chrono::steady_clock::now();
  double c0 = cpu_seconds();
  for (int r = 0; r < repeats; ++r) field.query(pts, sdf, obs);
  const double q = n / seconds_since(t0), q_cpu = n / (cpu_seconds() - c0);
  t0 = std::chrono::steady_clock::now();
  c0 = cpu_seconds();
  for (int r = 0; r < repeats; ++r) field.query_gradient(pts, sdf, grad, obs);
  const double g = n / seconds_since(t0), g_cpu = n / (cpu_seconds() - c0);
  std::printf(
      "{\"bench\": \"query\", \"field\": \"%s\", \"method\": \"%s\", \"bits\": %d, \"threads\": %d, "
      "\"points\": %zu, "
      "\"corners\": %zu, \"queries_per_s\": %.0f, \"grad_queries_per_s\": %.0f, \"queries_per_cpu_s\": %.0f, "
      "\"grad_queries_per_cpu_s\": %.0f, \"peak_rss_mb\": %.1f, \"load_average\": %.2f}\n",
      args.trainable ? "trainable" : "baked", feature_mode_name(mc.mode), mc.bits,
      tc.threads > 0 ? tc.threads : omp_get_max_threads(), pts.size(), total_corners(map), q, g, q_cpu, g_cpu,
      peak_rss_mb(), load_average());
  return kExitOk;
}

// How much of a map a tile version re-sends: train the street map in stages, bake after each, and size
// the delta against the previous bake, exact and with each dead band on the float rows (settle_onto).
int bench_deltas(const EngineOptions& args) {
  const ModelConfig mc = model_config(args);
  TrainConfig tc;
  tc.threads = args.threads;
  tc.batch = args.batch;
  StreetRun run(args, mc, tc, 2);
  const NeuralMap& map = run.map;
  Trainer& trainer = run.trainer;
  const std::vector<float> tolerances = {0.05f, 0.2f, 1.0f, 1e30f};
  int done = 0;
  BakedMap previous;
  for (const int steps : {100, 200, 1000, 2000, 4000}) {
    trainer.train(steps - done);
    BakedMap next = bake(map);
    if (done > 0) {
      std::printf(
          "{\"bench\": \"deltas\", \"method\": \"%s\", \"bits\": %d, \"steps\": %d, \"since\": %d, "
          "\"snapshot_bytes\": %zu, \"delta_bytes\": %zu",
          feature_mode_name(mc.mode), mc.bits, steps, steps - done, encode_map_delta(nullptr, 0, next).size(),
          encode_map_delta(&previous, 1, next).size());
      for (const float tol : tolerances)
        std::printf(", \"%s\": %zu",
                    tol > 1e29f ? "delta_bytes_rows_kept"
                                : ("delta_bytes_band_" + std::to_string(tol).substr(0, 4)).c_str(),
                    encode_map_delta(&previous, 1, settle_onto(previous, next, tol)).size());
      std::printf(", \"load_average\": %.2f}\n", load_average());
      std::fflush(stdout);
    }
    previous = std::move(next);
    done = steps;
  }
  return kExitOk;
}

// The options the engine benchmarks share, bound to `o`.
void add_engine_options(CLI::App& sub, EngineOptions& o) {
  sub.add_option("-m,--method", o.method,
                 "feature mode (dnmap, shine, vq, decomposition-naive, dnmap-discrete)")
      ->check(CLI::IsMember({"dnmap", "shine", "vq", "decomposition-naive", "dnmap-discrete"}));
  sub.add_option("-b,--bits", o.bits, "bits per corner code")->check(CLI::Range(1, 16));
  sub.add_option("--dim", o.dim, "feature dimension D")->check(CLI::Range(1, 64));
  sub.add_option("-j,--threads", o.threads, "OpenMP threads (0: all)")->check(CLI::Range(0, 1024));
  sub.add_option("--hits", o.hits, "LiDAR hits of the generated street")
      ->check(CLI::Range(1000LL, 100000000LL));
}

void add_quality_bench(CLI::App& bench, Action& action) {
  auto o = std::make_shared<bench::QualityOptions>();
  auto scans = std::make_shared<int>(15);
  auto seed = std::make_shared<int>(1);
  auto sets = std::make_shared<KeyValues>();
  auto* sub = bench.add_subcommand("quality",
                                   "paper Tables 1 and 3: every method and bit width, mapped and evaluated");
  sub->footer(
      "Maps one KITTI-layout sequence with every method and bit width of the paper's Table 1 (vq 4/6/8,\n"
      "dnmap-discrete 4/6/8, shine, dnmap 4/6/8), evaluates each mesh against the ground-truth mesh, and "
      "runs\n"
      "the Table 3 ablation (F-score every K iterations; it/s of the basic and the efficient Eq. 14 path) "
      "for\n"
      "shine, dnmap 8 and vq / decomposition-naive / dnmap-discrete at 4/6/8 bits. Writes DIR/quality.md,\n"
      "DIR/quality.json and DIR/quality.svg (F-score against representation storage, log x). Tables and "
      "JSON\n"
      "on stdout; progress and a line per method on stderr.");
  auto* data = sub->add_option("-d,--data", o->data,
                               "KITTI-layout sequence (default: simulate one into DIR/sim/robot_0)")
                   ->type_name("SEQ");
  sub->add_option("-g,--gt", o->gt, "ground-truth mesh (default SEQ/../gt_observed.ply)")->type_name("MESH");
  sub->add_option("-o,--out", o->out, "output folder (created)")->type_name("DIR")->required();
  const auto steps = CLI::Range(0, 100000000);
  sub->add_option("--iterations", o->iterations, "Table 1 training steps (the paper's 20000)")->check(steps);
  sub->add_option("--ablation-iterations", o->ablation_iterations,
                  "Table 3 training steps (paper 50000; 0 skips Table 3)")
      ->check(steps);
  sub->add_option("--ablation-every", o->ablation_every, "evaluate every K steps (paper 10000)")
      ->check(steps);
  sub->add_option("--speed-iterations", o->speed_iterations, "timed steps for the it/s of each path")
      ->check(steps);
  sub->add_option("--methods", o->methods,
                  "comma list of labels (vq-4, shine, dnmap-8, decomposition-naive-6, ...) or mode names "
                  "(vq = vq-4,vq-6,vq-8); default all")
      ->type_name("LIST");
  sub->add_option("--ablation-methods", o->ablation_methods, "the same for Table 3 (default: --methods)")
      ->type_name("LIST");
  add_key_option(*sub, "--set", *sets, "",
                 "pipeline config override (repeatable; see dnmap map --print-config)")
      ->type_name("SECTION.KEY=V");
  sub->add_option("--scans", *scans, "the simulated sequence: scans of robot 0")
      ->check(CLI::Range(1, 100000))
      ->excludes(data);
  sub->add_option("--seed", *seed, "the simulated sequence: city seed")
      ->check(CLI::Range(0, 100000000))
      ->excludes(data);
  auto quiet = std::make_shared<bool>(false);
  sub->add_flag("-q,--quiet", *quiet, "no progress bar (the line per method stays)");
  on_selected(*sub, action, [o, scans, seed, sets, quiet] {
    bench::QualityOptions q = *o;
    for (const auto& [key, value] : *sets) q.overrides.push_back(key + "=" + value);
    q.route.scans = *scans;
    q.city.seed = q.route.seed = q.lidar.seed = static_cast<uint64_t>(*seed);
    q.log = [](const std::string& line) { std::cerr << "bench quality: " << line << std::endl; };
    std::unique_ptr<ProgressBar> bar;
    std::string current;
    if (!*quiet)
      q.progress = [&bar, &current](const std::string& name, long done, long total) {
        if (name != current || !bar)
          bar = std::make_unique<ProgressBar>("bench quality: " + name, total), current = name;
        bar->update(done);
        if (done >= total) bar->finish();
      };
    const bench::QualityReport report = bench::run_quality_bench(q);
    std::cout << bench::to_markdown(report) << "\n" << bench::to_json(report);
    std::cerr << "bench quality: wrote " << (q.out / "quality.md").string()
              << ", quality.json, quality.svg\n";
    return kExitOk;
  });
}

}  // namespace

void add_bench_command(CLI::App& app, Action& action) {
  auto* bench = app.add_subcommand(
      "bench", "benchmarks: bench train | query | deltas | quality (paper Tables 1 and 3)");
  bench->require_subcommand(1);

  auto train = std::make_shared<EngineOptions>();
  auto* t = bench->add_subcommand("train", "training steps per second on a generated street (one JSON line)");
  add_engine_options(*t, *train);
  t->add_option("--batch", train->batch, "samples per step")->check(CLI::Range(1, 10000000));
  t->add_option("-n,--iterations", train->iterations, "timed steps")->check(CLI::Range(1, 100000000));
  t->add_option("--eikonal-weight", train->eikonal_weight, "Eikonal loss weight")
      ->check(CLI::Range(0.0, 100.0));
  on_selected(*t, action, [train] { return bench_train(*train); });

  auto query = std::make_shared<EngineOptions>();
  auto* q = bench->add_subcommand(
      "query", "SDF (and SDF + gradient) queries per second on a trained map (one JSON line)");
  add_engine_options(*q, *query);
  q->add_option("--train-iterations", query->train_iterations, "steps trained before timing")
      ->check(CLI::Range(0, 100000000));
  q->add_option("--repeats", query->repeats, "timed passes over the points")->check(CLI::Range(1, 100000));
  q->add_flag("--trainable", query->trainable, "time the trainable map instead of the baked one");
  on_selected(*q, action, [query] { return bench_query(*query); });

  auto deltas = std::make_shared<EngineOptions>();
  deltas->batch = 4096;
  auto* d =
      bench->add_subcommand("deltas", "tile delta bytes between training stages (one JSON line per stage)");
  add_engine_options(*d, *deltas);
  d->add_option("--batch", deltas->batch, "samples per step")->check(CLI::Range(1, 10000000));
  on_selected(*d, action, [deltas] { return bench_deltas(*deltas); });

  add_quality_bench(*bench, action);
}

}  // namespace dnmap::cli
