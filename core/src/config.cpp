#include "dnmap/config.hpp"

#include <limits>

#include "dnmap/config_table.hpp"

namespace dnmap {

namespace {

FeatureMode parse_mode(const std::string& text) {
  return parse_feature_mode(text);
}
std::string show_mode(FeatureMode m) {
  return feature_mode_name(m);
}
Interpolation parse_interp(const std::string& text) {
  return parse_interpolation(text);
}
std::string show_interp(Interpolation i) {
  return interpolation_name(i);
}
std::string show_free_mode(FreeSpaceMode m) {
  return to_string(m);
}
std::string show_mesh_method(MeshMethod m) {
  return mesh_method_name(m);
}

const TextRule kPath{"a path (empty: default)"};

using C = PipelineConfig;

// One entry per key, in the order printed: a table, long because the pipeline has that many keys.
std::vector<ConfigEntry<C>> entries() {
    std::vector<ConfigEntry<C>> t;
    // data
    t.push_back(int_key<C>(
        "data.first_frame", [](C& c) -> int& { return c.data.first_frame; }, 0, 100000000,
        "first frame of the sequence to use"));
    t.push_back(int_key<C>(
        "data.last_frame", [](C& c) -> int& { return c.data.last_frame; }, -1, 100000000,
        "last frame (inclusive), -1 = the last one"));
    t.push_back(int_key<C>(
        "data.step", [](C& c) -> int& { return c.data.step; }, 1, 100000, "use every step-th frame"));
    t.push_back(text_key<C>(
        "data.pose_file", [](C& c) -> std::string& { return c.data.pose_file; },
        "pose file (default DIR/poses.txt or DIR/poses.csv)", kPath));
    t.push_back(text_key<C>(
        "data.calib_file", [](C& c) -> std::string& { return c.data.calib_file; },
        "KITTI calib.txt with Tr (default DIR/calib.txt)", kPath));
    t.push_back(int_key<C>(
        "data.holdout", [](C& c) -> int& { return c.data.holdout; }, 0, 100000,
        "K > 1: frames i % K == K - 1 are held out for evaluation (0: none)"));
    t.push_back(real_key<C>(
        "data.min_range", [](C& c) -> float& { return c.data.preprocess.min_range; }, 0, 1000, Lower::closed,
        "m, closer points are dropped"));
    t.push_back(real_key<C>(
        "data.max_range", [](C& c) -> float& { return c.data.preprocess.max_range; }, 0, 10000, Lower::open,
        "m, farther points are dropped"));
    t.push_back(real_key<C>(
        "data.min_z", [](C& c) -> float& { return c.data.preprocess.min_z; }, -1000, 1000, Lower::closed,
        "m, sensor-frame height below which points are dropped"));
    t.push_back(real_key<C>(
        "data.voxel_size", [](C& c) -> float& { return c.data.preprocess.voxel_size; }, 0, 10, Lower::open,
        "m, voxel down-sampling of each scan"));
    // sampling
    t.push_back(int_key<C>(
        "sampling.surface_samples", [](C& c) -> int& { return c.sampling.surface_samples; }, 0, 1000,
        "N_S, samples per ray in the +-band_sigmas*s band"));
    t.push_back(int_key<C>(
        "sampling.free_samples", [](C& c) -> int& { return c.sampling.free_samples; }, 0, 1000,
        "N_F, free-space samples per ray"));
    t.push_back(real_key<C>(
        "sampling.band_sigmas", [](C& c) -> float& { return c.sampling.band_sigmas; }, 0, 100, Lower::open,
        "half-width of the surface band in units of s (paper: 3)"));
    t.push_back(enum_key<C>(
        "sampling.free_mode", [](C& c) -> FreeSpaceMode& { return c.sampling.free_mode; },
        parse_free_space_mode, show_free_mode, {FreeSpaceMode::kUniform, FreeSpaceMode::kDepthRatio},
        "uniform sensor..end point, or SHINE's depth ratio"));
    t.push_back(real_key<C>(
        "sampling.begin_ratio", [](C& c) -> float& { return c.sampling.begin_ratio; }, 0, 0.999999, Lower::closed,
        "depth_ratio mode: lowest ratio"));
    t.push_back(real_key<C>(
        "sampling.end_dist", [](C& c) -> float& { return c.sampling.end_dist; }, 0, 100, Lower::closed,
        "m, depth_ratio mode: reach behind the end point"));
    t.push_back(int_key<C>(
        "sampling.seed", [](C& c) -> std::uint64_t& { return c.sampling.seed; }, 0,
        std::numeric_limits<long long>::max(), "sampling seed"));
    // model
    t.push_back(real_key<C>(
        "model.leaf_size", [](C& c) -> float& { return c.model.leaf_size; }, 0.01, 100, Lower::closed,
        "m, finest voxel"));
    t.push_back(int_key<C>(
        "model.feature_levels", [](C& c) -> int& { return c.model.feature_levels; }, 1, 8,
        "L, octree levels holding features"));
    t.push_back(int_key<C>(
        "model.feature_dim", [](C& c) -> int& { return c.model.feature_dim; }, 1, 64,
        "D, feature dimension"));
    t.push_back(int_key<C>(
        "model.bits", [](C& c) -> int& { return c.model.bits; }, 1, 16, "B, bits per corner"));
    t.push_back(enum_key<C>(
        "model.mode", [](C& c) -> FeatureMode& { return c.model.mode; }, parse_mode, show_mode,
        {FeatureMode::kDnmap, FeatureMode::kDnmapDiscrete, FeatureMode::kShine, FeatureMode::kVq,
         FeatureMode::kDecompositionNaive},
        "feature mode"));
    t.push_back(int_key<C>(
        "model.hidden_dim", [](C& c) -> int& { return c.model.hidden_dim; }, 1, 256, "decoder hidden width"));
    t.push_back(real_key<C>(
        "model.sigma", [](C& c) -> float& { return c.model.sigma; }, 0, 10, Lower::open,
        "s of Eq. 3 (m); also sets the sampling band"));
    t.push_back(int_key<C>(
        "model.seed", [](C& c) -> std::uint64_t& { return c.model.seed; }, 0,
        std::numeric_limits<long long>::max(), "initialisation seed"));
    t.push_back(bool_key<C>(
        "model.efficient", [](C& c) -> bool& { return c.model.efficient; },
        "Eq. 14 efficient implementation"));
    t.push_back(bool_key<C>(
        "model.half_continuous", [](C& c) -> bool& { return c.model.half_continuous; },
        "baked maps store the continuous embeddings at half precision"));
    t.push_back(enum_key<C>(
        "model.interpolation", [](C& c) -> Interpolation& { return c.model.interpolation; }, parse_interp,
        show_interp, {Interpolation::kTrilinear, Interpolation::kSmoothstep},
        "corner interpolation (paper: trilinear)"));
    // train
    t.push_back(int_key<C>(
        "train.iterations", [](C& c) -> int& { return c.train.iterations; }, 0, 100000000,
        "optimisation steps"));
    t.push_back(int_key<C>(
        "train.batch", [](C& c) -> int& { return c.train.batch; }, 1, 10000000, "samples per step"));
    t.push_back(real_key<C>(
        "train.lr", [](C& c) -> float& { return c.train.lr; }, 0, 10, Lower::open, "Adam learning rate"));
    t.push_back(int_key<C>(
        "train.lr_drop_iteration", [](C& c) -> int& { return c.train.lr_drop_iteration; }, 0, 100000000,
        "iteration at which lr is multiplied by lr_drop_factor"));
    t.push_back(real_key<C>(
        "train.lr_drop_factor", [](C& c) -> float& { return c.train.lr_drop_factor; }, 0, 1, Lower::open,
        "learning-rate decay factor"));
    t.push_back(real_key<C>(
        "train.weight_decay", [](C& c) -> float& { return c.train.weight_decay; }, 0, 1, Lower::closed,
        "decoder weight decay"));
    t.push_back(real_key<C>(
        "train.eikonal_weight", [](C& c) -> float& { return c.train.eikonal_weight; }, 0, 100, Lower::closed,
        "Eikonal loss weight (Eq. 5)"));
    t.push_back(bool_key<C>(
        "train.freeze_shared", [](C& c) -> bool& { return c.train.freeze_shared; },
        "freeze decoder and component sets"));
    t.push_back(int_key<C>(
        "train.threads", [](C& c) -> int& { return c.train.threads; }, 0, 1024,
        "OpenMP threads, 0 = default"));
    t.push_back(real_key<C>(
        "train.beta1", [](C& c) -> float& { return c.train.beta1; }, 0, 0.999999, Lower::closed, "Adam beta1"));
    t.push_back(real_key<C>(
        "train.beta2", [](C& c) -> float& { return c.train.beta2; }, 0, 0.999999, Lower::closed, "Adam beta2"));
    t.push_back(real_key<C>(
        "train.eps", [](C& c) -> float& { return c.train.eps; }, 0, 1, Lower::open, "Adam epsilon"));
    t.push_back(int_key<C>(
        "train.seed", [](C& c) -> std::uint64_t& { return c.train.seed; }, 0,
        std::numeric_limits<long long>::max(), "batch sampling seed"));
    // mesh
    t.push_back(real_key<C>(
        "mesh.resolution", [](C& c) -> float& { return c.mesh.resolution; }, 0, 10, Lower::open,
        "m, grid spacing (rounded down to divide the leaf)"));
    t.push_back(enum_key<C>(
        "mesh.method", [](C& c) -> MeshMethod& { return c.mesh.method; }, parse_mesh_method, show_mesh_method,
        {MeshMethod::kMarchingCubes, MeshMethod::kMarchingTetrahedra},
        "marching cubes or marching tetrahedra (about 3x the triangles)"));
    t.push_back(int_key<C>(
        "mesh.min_component_triangles", [](C& c) -> int& { return c.mesh.min_component_triangles; }, 0,
        100000000, "pieces with fewer triangles are removed"));
    t.push_back(int_key<C>(
        "mesh.block_cells", [](C& c) -> int& { return c.mesh.block_cells; }, 1, 512,
        "cells per block edge (memory bound)"));
    // eval
    t.push_back(int_key<C>(
        "eval.sample_count", [](C& c) -> std::size_t& { return c.eval.sample_count; }, 1, 1000000000,
        "points sampled on each mesh"));
    t.push_back(real_key<C>(
        "eval.downsample", [](C& c) -> float& { return c.eval.downsample; }, 0, 10, Lower::open,
        "m, voxel down-sampling of both clouds"));
    t.push_back(real_key<C>(
        "eval.trunc_acc", [](C& c) -> float& { return c.eval.trunc_acc; }, 0, 1000, Lower::open,
        "m, accuracy distances above are dropped"));
    t.push_back(real_key<C>(
        "eval.trunc_com", [](C& c) -> float& { return c.eval.trunc_com; }, 0, 1000, Lower::open,
        "m, completion distances are clamped here"));
    t.push_back(real_key<C>(
        "eval.threshold", [](C& c) -> float& { return c.eval.threshold; }, 0, 1000, Lower::open,
        "m, precision/recall threshold"));
    t.push_back(real_key<C>(
        "eval.crop_z_margin", [](C& c) -> float& { return c.eval.crop_z_margin; }, 0, 1000, Lower::closed,
        "m, GT box widening in z before cropping"));
    t.push_back(int_key<C>(
        "eval.seed", [](C& c) -> std::uint64_t& { return c.eval.seed; }, 0,
        std::numeric_limits<long long>::max(), "surface sampling seed"));
    return t;
}

}  // namespace

const ConfigTable<PipelineConfig>& pipeline_config_table() {
  static const ConfigTable<PipelineConfig> table(entries());
  return table;
}

const std::vector<ConfigKey>& config_keys() {
  static const std::vector<ConfigKey> keys = pipeline_config_table().keys();
  return keys;
}

void set_config_value(PipelineConfig& config, const std::string& key, const std::string& value) {
  pipeline_config_table().set(config, key, value);
}

std::string get_config_value(const PipelineConfig& config, const std::string& key) {
  return pipeline_config_table().get(config, key);
}

void apply_override(PipelineConfig& config, const std::string& assignment) {
  pipeline_config_table().apply_override(config, assignment);
}

void apply_yaml(PipelineConfig& config, const std::string& yaml_text, const std::string& source) {
  pipeline_config_table().apply_yaml(config, yaml_text, source);
}

PipelineConfig load_config(const std::filesystem::path& path) {
  PipelineConfig c;
  pipeline_config_table().apply_file(c, path);
  c.validate();
  return c;
}

std::string to_yaml(const PipelineConfig& config) {
  return pipeline_config_table().to_yaml(config);
}

std::string to_markdown(const PipelineConfig& config) {
  return markdown_key_table(pipeline_config_table().markdown_keys(config));
}

void PipelineConfig::validate() const {
  if (data.last_frame >= 0 && data.last_frame < data.first_frame)
    throw Error("config keys data.first_frame/data.last_frame: last_frame " +
                std::to_string(data.last_frame) + " is before first_frame " +
                std::to_string(data.first_frame));
  if (data.holdout == 1) throw Error("config key data.holdout: 1 would hold out every frame (use 0 or >= 2)");
  if (!(data.preprocess.max_range > data.preprocess.min_range))
    throw Error("config keys data.min_range/data.max_range: max_range must exceed min_range");
  if (sampling.surface_samples + sampling.free_samples == 0)
    throw Error(
        "config keys sampling.surface_samples/sampling.free_samples: at least one sample per ray is needed");
  mesh.validate();
  eval.validate();
  try {
    model.validate();
    train.validate();
  } catch (const Error& e) {
    throw Error(std::string("config section model/train: ") + e.what());
  }
}

SamplingConfig PipelineConfig::sampling_config() const {
  SamplingConfig s = sampling;
  s.sigma = model.sigma;
  return s;
}

DatasetOptions PipelineConfig::dataset_options() const {
  DatasetOptions o;
  o.first_frame = data.first_frame;
  o.last_frame = data.last_frame;
  o.step = data.step;
  o.pose_file = data.pose_file;
  o.calib_file = data.calib_file;
  return o;
}

}  // namespace dnmap
