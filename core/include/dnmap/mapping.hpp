#pragma once
// The offline mapping pipeline: posed scans -> training samples (and held-out ground truth).
#include <cstddef>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "dnmap/config.hpp"
#include "dnmap/dataset.hpp"
#include "dnmap/metrics.hpp"
#include "dnmap/neural_map.hpp"
#include "dnmap/sample.hpp"
#include "dnmap/trainer.hpp"

namespace dnmap {

// With holdout K > 1, frame i is held out of training when i % K == K - 1 (so every held-out frame has
// training frames on both sides); K = 0 holds out nothing.
bool is_holdout_frame(int frame, int holdout);

struct PreparedData {
  SampleSet samples;                  // training samples of the frames used for training
  std::vector<Vec3f> surface_points;  // near-surface sample positions: where the octree is allocated
  std::vector<Vec3f> holdout_points;  // preprocessed end points of the held-out frames (world frame)
  std::size_t training_frames = 0, holdout_frames = 0;
  std::size_t raw_points = 0;         // read from the scan files (finite)
  std::size_t dropped_nonfinite = 0;  // NaN / inf points dropped while reading
  std::size_t rays = 0;               // end points left after cropping and down-sampling (training)
};

// Preprocessed end points (world frame) of the selected frames; with `holdout_only`, only of the frames
// held out by config.data.holdout. The ground truth of a KITTI evaluation.
std::vector<Vec3f> collect_points(const Dataset& dataset, const PipelineConfig& config, bool holdout_only);

// Reads, preprocesses and samples every selected frame. `progress(done, total)` after each frame.
PreparedData prepare_data(const Dataset& dataset, const PipelineConfig& config,
                          const std::function<void(std::size_t, std::size_t)>& progress = {});

struct MappingCallbacks {
  std::function<void(const std::string&)> stage;        // "prepare", "train", "mesh", "eval"
  std::function<void(std::size_t, std::size_t)> frame;  // frames prepared of total
  std::function<void(const TrainStats&)> step;          // after every training step
};

struct MappingResult {
  PreparedData data;  // samples released after training; counts kept
  std::unique_ptr<NeuralMap> map;
  TriangleMesh mesh;
  std::optional<Metrics> holdout;  // mesh vs held-out frames, when data.holdout > 1
  TrainStats last;
  double prepare_seconds = 0, train_seconds = 0, mesh_seconds = 0, eval_seconds = 0;
};

// The whole offline pipeline: prepare, allocate the octree on the near-surface samples, train for
// train.iterations, mesh the trained field, and evaluate against held-out frames.
MappingResult run_mapping(const Dataset& dataset, const PipelineConfig& config,
                          const MappingCallbacks& callbacks = {});

}  // namespace dnmap
