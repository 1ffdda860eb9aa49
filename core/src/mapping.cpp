#include "dnmap/mapping.hpp"

#include <chrono>

#include "dnmap/mesher.hpp"
#include "dnmap/ray_sampler.hpp"

namespace dnmap {

bool is_holdout_frame(int frame, int holdout) {
  return holdout > 1 && frame % holdout == holdout - 1;
}

std::vector<Vec3f> collect_points(const Dataset& dataset, const PipelineConfig& config, bool holdout_only) {
  std::vector<Vec3f> out;
  for (std::size_t i = 0; i < dataset.size(); ++i) {
    if (holdout_only && !is_holdout_frame(dataset.frame_index(i), config.data.holdout)) continue;
    const PreparedScan prepared = preprocess(dataset.load(i), config.data.preprocess);
    out.insert(out.end(), prepared.points.begin(), prepared.points.end());
  }
  return out;
}

PreparedData prepare_data(const Dataset& dataset, const PipelineConfig& config,
                          const std::function<void(std::size_t, std::size_t)>& progress) {
  config.validate();
  const RaySampler sampler(config.sampling_config());
  PreparedData out;
  for (std::size_t i = 0; i < dataset.size(); ++i) {
    const Scan scan = dataset.load(i);
    out.raw_points += scan.points.size();
    out.dropped_nonfinite += scan.dropped_nonfinite;
    const PreparedScan prepared = preprocess(scan, config.data.preprocess);
    if (is_holdout_frame(scan.frame, config.data.holdout)) {
      out.holdout_points.insert(out.holdout_points.end(), prepared.points.begin(), prepared.points.end());
      ++out.holdout_frames;
    } else {
      const std::size_t first = out.samples.size();
      sampler.sample(prepared, out.samples);
      for (std::size_t s = first; s < out.samples.size(); ++s)
        if (out.samples[s].near_surface) out.surface_points.push_back(out.samples[s].position());
      out.rays += prepared.points.size();
      ++out.training_frames;
    }
    if (progress) progress(i + 1, dataset.size());
  }
  if (out.training_frames == 0)
    throw Error("no training frames left (check data.first_frame/last_frame/holdout)");
  if (out.samples.empty())
    throw Error("no samples: every point was cropped (check data.min_range/max_range/min_z)");
  return out;
}

namespace {

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

MappingResult run_mapping(const Dataset& dataset, const PipelineConfig& config,
                          const MappingCallbacks& callbacks) {
  config.validate();
  auto stage = [&](const char* name) {
    if (callbacks.stage) callbacks.stage(name);
  };
  MappingResult r;
  auto t0 = std::chrono::steady_clock::now();
  stage("prepare");
  r.data = prepare_data(dataset, config, callbacks.frame);
  r.map = std::make_unique<NeuralMap>(config.model);
  r.map->allocate(r.data.surface_points);
  r.data.surface_points = {};
  r.prepare_seconds = seconds_since(t0);

  t0 = std::chrono::steady_clock::now();
  stage("train");
  {
    Trainer trainer(*r.map, config.train);
    trainer.set_samples(r.data.samples);
    r.data.samples = {};  // the trainer holds its own copy
    r.last = trainer.train(config.train.iterations, callbacks.step);
  }
  r.train_seconds = seconds_since(t0);

  t0 = std::chrono::steady_clock::now();
  stage("mesh");
  r.mesh = extract_mesh(*r.map, config.mesh);
  r.mesh_seconds = seconds_since(t0);

  if (!r.data.holdout_points.empty()) {
    t0 = std::chrono::steady_clock::now();
    stage("eval");
    r.holdout = evaluate_mesh_against_points(r.mesh, r.data.holdout_points, config.eval);
    r.eval_seconds = seconds_since(t0);
  }
  return r;
}

}  // namespace dnmap
