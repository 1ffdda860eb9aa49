#pragma once
// The one place where configuration keys meet the plain structs of each module. Every parameter of the
// paper's implementation details (Sec. 5.1) is a key with the paper's MaiCity value as its default.
//
//   data:      frames, pose/calib files, held-out frames, range / height crop, voxel down-sampling
//   sampling:  N_S, N_F, the +-3s band, free-space scheme
//   model:     leaf size, octree levels L, feature dim D, bits B, feature mode, decoder width, s
//   train:     iterations, batch, learning rate schedule, weight decay, Eikonal weight
//   mesh:      marching resolution, small-piece removal
//   eval:      SHINE's evaluation protocol
//
// A YAML file holds any subset of these sections; `--set section.key=value` overrides on top. The keys
// are a table of dnmap/config_table.hpp, the engine every program's configuration shares: an unknown
// section or key, a malformed value or one out of range is a dnmap::Error naming the key (and the file
// and line for YAML) and the allowed range.
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "dnmap/config_table.hpp"
#include "dnmap/dataset.hpp"
#include "dnmap/mesher.hpp"
#include "dnmap/metrics.hpp"
#include "dnmap/model_config.hpp"
#include "dnmap/ray_sampler.hpp"
#include "dnmap/trainer.hpp"

namespace dnmap {

struct DataSettings {
  int first_frame = 0;
  int last_frame = -1;  // inclusive, -1 = last
  int step = 1;
  std::string pose_file;   // empty: DIR/poses.txt or DIR/poses.csv
  std::string calib_file;  // empty: DIR/calib.txt
  // K > 0: every frame i with i % K == K - 1 is left out of training and used as ground truth.
  int holdout = 0;
  PreprocessConfig preprocess;
};

struct PipelineConfig {
  DataSettings data;
  SamplingConfig sampling;  // sampling.sigma is not a key: it is model.sigma (see sampling_config())
  ModelConfig model;        // the engine's own structs, so the keys bind to what the engine reads
  TrainConfig train;
  MesherConfig mesh;  // mesh.box is a command-line option, not a key
  EvalConfig eval;

  // Cross-field checks after all keys are set; throws dnmap::Error naming the keys.
  void validate() const;
  // Module views with the shared parameters filled in.
  SamplingConfig sampling_config() const;
  DatasetOptions dataset_options() const;
};

// Every key of the pipeline (data, sampling, model, train, mesh, eval), in order.
const ConfigTable<PipelineConfig>& pipeline_config_table();
const std::vector<ConfigKey>& config_keys();

// Sets one key from text; throws naming the key and its allowed range.
void set_config_value(PipelineConfig& config, const std::string& key, const std::string& value);
std::string get_config_value(const PipelineConfig& config, const std::string& key);
// "section.key=value".
void apply_override(PipelineConfig& config, const std::string& assignment);
// Applies a YAML document (sections of key: value) on top of `config`. `source` names it in errors.
void apply_yaml(PipelineConfig& config, const std::string& yaml_text, const std::string& source);
PipelineConfig load_config(const std::filesystem::path& path);
// Every key with its effective value, by section, with the meaning and allowed range as a comment; it
// reads back (apply_yaml) to the same configuration.
std::string to_yaml(const PipelineConfig& config);
// The same as Markdown tables, one per section (key, effective value, allowed range, meaning): the
// generator of docs/configuration.md.
std::string to_markdown(const PipelineConfig& config);

}  // namespace dnmap
