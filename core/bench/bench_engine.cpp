// `dnmap bench train|query|deltas`: training and query throughput of the engine on a generated street
// scene, and the size of tile deltas between training stages.
// Prints one JSON object per run.
#include <omp.h>

#include <chrono>
#include <cstdio>
#include <ctime>
#include <fstream>
#include <iostream>
#include <string>

#include "commands.hpp"
#include "dnmap/args.hpp"
#include "dnmap/baked_map.hpp"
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
  StreetRun(const Args& args, const ModelConfig& mc, const TrainConfig& tc, uint64_t seed)
      : street(make_street(static_cast<size_t>(args.get_int("hits", 135000)), seed)),
        map(mc),
        trainer((map.allocate(street.near), map), tc) {
    trainer.set_samples(street.samples);
  }
};

ModelConfig model_config(const Args& args) {
  ModelConfig mc;
  mc.mode = parse_feature_mode(args.get_or("method", "dnmap"));
  mc.bits = static_cast<int>(args.get_int("bits", 8));
  mc.feature_dim = static_cast<int>(args.get_int("dim", 8));
  mc.validate();
  return mc;
}

size_t total_corners(const NeuralMap& map) {
  size_t n = 0;
  for (int l = 0; l < map.config().feature_levels; ++l) n += map.num_corners(l);
  return n;
}

int bench_train(const Args& args) {
  const ModelConfig mc = model_config(args);
  TrainConfig tc;
  tc.batch = static_cast<int>(args.get_int("batch", 8192));
  tc.threads = static_cast<int>(args.get_int("threads", 0));
  tc.eikonal_weight = static_cast<float>(args.get_double("eikonal-weight", 0.1));
  tc.validate();
  // 500 steps: a mapping run is thousands, and train() ends by bringing every row's Adam state up to date
  // (a one-off pass over all rows that 100 steps would over-weight); it is inside the timed part.
  const int iterations = static_cast<int>(args.get_int("iterations", 500));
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

int bench_query(const Args& args) {
  const ModelConfig mc = model_config(args);
  TrainConfig tc;
  tc.threads = static_cast<int>(args.get_int("threads", 0));
  StreetRun run(args, mc, tc, 2);
  const Street& street = run.street;
  const NeuralMap& map = run.map;
  run.trainer.train(static_cast<int>(args.get_int("train-iterations", 200)));
  const BakedMap baked = bake(map);
  const SdfField& field = args.flag("trainable") ? static_cast<const SdfField&>(map) : baked;
  const std::vector<Vec3f>& pts = street.near;
  std::vector<float> sdf(pts.size());
  std::vector<Vec3f> grad(pts.size());
  std::vector<uint8_t> obs(pts.size());
  const int repeats = static_cast<int>(args.get_int("repeats", 5));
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
      args.flag("trainable") ? "trainable" : "baked", feature_mode_name(mc.mode), mc.bits,
      tc.threads > 0 ? tc.threads : omp_get_max_threads(), pts.size(), total_corners(map), q, g, q_cpu, g_cpu,
      peak_rss_mb(), load_average());
  return kExitOk;
}

// How much of a map a tile version re-sends: train the street map in stages, bake after each, and size
// the delta against the previous bake, exact and with each dead band on the float rows (settle_onto).
int bench_deltas(const Args& args) {
  const ModelConfig mc = model_config(args);
  TrainConfig tc;
  tc.threads = static_cast<int>(args.get_int("threads", 0));
  tc.batch = static_cast<int>(args.get_int("batch", 4096));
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
      std::printf("{\"bench\": \"deltas\", \"method\": \"%s\", \"bits\": %d, \"steps\": %d, \"since\": %d, "
                  "\"snapshot_bytes\": %zu, \"delta_bytes\": %zu",
                  feature_mode_name(mc.mode), mc.bits, steps, steps - done, encode_map_delta(nullptr, 0, next).size(),
                  encode_map_delta(&previous, 1, next).size());
      for (const float tol : tolerances)
        std::printf(", \"%s\": %zu", tol > 1e29f ? "delta_bytes_rows_kept" : ("delta_bytes_band_" + std::to_string(tol).substr(0, 4)).c_str(),
                    encode_map_delta(&previous, 1, settle_onto(previous, next, tol)).size());
      std::printf(", \"load_average\": %.2f}\n", load_average());
      std::fflush(stdout);
    }
    previous = std::move(next);
    done = steps;
  }
  return kExitOk;
}

struct BenchEntry {
  const char* name;
  int (*run)(const Args&);
  const char* help;  // the benchmark's own --help; null: the common usage
};

// One line per benchmark; other modules add theirs here.
const BenchEntry kBenches[] = {
    {"train", bench_train, nullptr},
    {"query", bench_query, nullptr},
    {"deltas", bench_deltas, nullptr},
    {"quality", bench::bench_quality, bench::kQualityHelp},
};

}  // namespace

int cmd_bench(int argc, const char* const* argv) {
  const Args args(argc, argv,
                  {"method",
                   "bits",
                   "dim",
                   "batch",
                   "threads",
                   "iterations",
                   "hits",
                   "eikonal-weight",
                   "train-iterations",
                   "repeats",
                   "data",
                   "gt",
                   "out",
                   "ablation-iterations",
                   "ablation-every",
                   "speed-iterations",
                   "methods",
                   "ablation-methods",
                   "set",
                   "scans",
                   "seed"},
                  {"help", "trainable"});
  for (const auto& b : kBenches)
    if (args.flag("help") && b.help && !args.positional().empty() && args.positional()[0] == b.name) {
      std::cout << b.help;
      return kExitOk;
    }
  if (args.flag("help") || args.positional().empty()) {
    std::cout << "usage: dnmap bench <train|query|deltas> [--method dnmap] [--bits 8] [--batch 8192] [--threads N]\n"
                 "       [--iterations 500] [--hits 135000] [--train-iterations 200] [--repeats 5] [--trainable]\n"
                 "       dnmap bench quality --out DIR [...]   (dnmap bench quality --help)\n";
    return args.flag("help") ? kExitOk : kExitUsage;
  }
  for (const auto& b : kBenches)
    if (args.positional()[0] == b.name) return b.run(args);
  std::cerr << "dnmap bench: unknown benchmark '" << args.positional()[0] << "'\n";
  return kExitUsage;
}

}  // namespace dnmap::cli
