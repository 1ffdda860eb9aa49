#include "dnmap/config.hpp"

#include <yaml-cpp/yaml.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <functional>
#include <limits>
#include <sstream>

#include "dnmap/parse.hpp"

namespace dnmap {

namespace {

using Setter = std::function<void(PipelineConfig&, const std::string&)>;
using Getter = std::function<std::string(const PipelineConfig&)>;

struct KeyImpl {
  ConfigKey key;
  Setter set;
  Getter get;
};

// The shortest text that reads back as the same float (keys are floats: 0.05, not 0.0500000007).
std::string format_real(double v) {
  char buf[64];
  for (int precision = 6; precision <= 17; ++precision) {
    std::snprintf(buf, sizeof(buf), "%.*g", precision, v);
    if (static_cast<float>(std::strtod(buf, nullptr)) == static_cast<float>(v)) break;
  }
  return buf;
}

std::string out_of_range(const std::string& key, const std::string& value, const std::string& range) {
  return "config key " + key + ": value '" + value + "' is out of range (allowed: " + range + ")";
}

template <class T>
KeyImpl real_key(std::string name, T& (*ref)(PipelineConfig&), double lo, double hi, bool lo_open,
                 std::string help) {
  const std::string range = std::string(lo_open ? "(" : "[") + format_real(lo) + ", " + format_real(hi) + "]";
  KeyImpl k{{name, range, std::move(help)}, nullptr, nullptr};
  k.set = [name, ref, lo, hi, lo_open, range](PipelineConfig& c, const std::string& text) {
    const double v = parse_double(text, "config key " + name);
    if (!std::isfinite(v) || v < lo || v > hi || (lo_open && v == lo))
      throw Error(out_of_range(name, text, range));
    ref(c) = static_cast<T>(v);
  };
  k.get = [ref](const PipelineConfig& c) { return format_real(ref(const_cast<PipelineConfig&>(c))); };
  return k;
}

template <class T>
KeyImpl int_key(std::string name, T& (*ref)(PipelineConfig&), long long lo, long long hi, std::string help) {
  const std::string range = "integer in [" + std::to_string(lo) + ", " + std::to_string(hi) + "]";
  KeyImpl k{{name, range, std::move(help)}, nullptr, nullptr};
  k.set = [name, ref, lo, hi, range](PipelineConfig& c, const std::string& text) {
    const long long v = parse_int(text, "config key " + name);
    if (v < lo || v > hi) throw Error(out_of_range(name, text, range));
    ref(c) = static_cast<T>(v);
  };
  k.get = [ref](const PipelineConfig& c) { return std::to_string(ref(const_cast<PipelineConfig&>(c))); };
  return k;
}

KeyImpl bool_key(std::string name, bool& (*ref)(PipelineConfig&), std::string help) {
  KeyImpl k{{name, "true or false", std::move(help)}, nullptr, nullptr};
  k.set = [name, ref](PipelineConfig& c, const std::string& text) {
    if (text == "true" || text == "1" || text == "yes" || text == "on")
      ref(c) = true;
    else if (text == "false" || text == "0" || text == "no" || text == "off")
      ref(c) = false;
    else
      throw Error(out_of_range(name, text, "true or false"));
  };
  k.get = [ref](const PipelineConfig& c) {
    return std::string(ref(const_cast<PipelineConfig&>(c)) ? "true" : "false");
  };
  return k;
}

// An enum key: `set` parses (throwing for unknown names), `show` prints.
template <class E>
KeyImpl enum_key(std::string name, E& (*ref)(PipelineConfig&), E (*parse)(const std::string&),
                 std::string (*show)(E), std::string range, std::string help) {
  KeyImpl k{{name, range, std::move(help)}, nullptr, nullptr};
  k.set = [name, ref, parse, range](PipelineConfig& c, const std::string& text) {
    try {
      ref(c) = parse(text);
    } catch (const Error&) {
      throw Error(out_of_range(name, text, range));
    }
  };
  k.get = [ref, show](const PipelineConfig& c) { return show(ref(const_cast<PipelineConfig&>(c))); };
  return k;
}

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

KeyImpl path_key(std::string name, std::string& (*ref)(PipelineConfig&), std::string help) {
  KeyImpl k{{name, "a path (empty: default)", std::move(help)}, nullptr, nullptr};
  k.set = [ref](PipelineConfig& c, const std::string& text) { ref(c) = text; };
  k.get = [ref](const PipelineConfig& c) { return "\"" + ref(const_cast<PipelineConfig&>(c)) + "\""; };
  return k;
}

using C = PipelineConfig;

const std::vector<KeyImpl>& table() {
  static const std::vector<KeyImpl> keys = [] {
    std::vector<KeyImpl> t;
    // data
    t.push_back(int_key<int>(
        "data.first_frame", [](C& c) -> int& { return c.data.first_frame; }, 0, 100000000,
        "first frame of the sequence to use"));
    t.push_back(int_key<int>(
        "data.last_frame", [](C& c) -> int& { return c.data.last_frame; }, -1, 100000000,
        "last frame (inclusive), -1 = the last one"));
    t.push_back(int_key<int>(
        "data.step", [](C& c) -> int& { return c.data.step; }, 1, 100000, "use every step-th frame"));
    t.push_back(path_key(
        "data.pose_file", [](C& c) -> std::string& { return c.data.pose_file; },
        "pose file (default DIR/poses.txt or DIR/poses.csv)"));
    t.push_back(path_key(
        "data.calib_file", [](C& c) -> std::string& { return c.data.calib_file; },
        "KITTI calib.txt with Tr (default DIR/calib.txt)"));
    t.push_back(int_key<int>(
        "data.holdout", [](C& c) -> int& { return c.data.holdout; }, 0, 100000,
        "K > 1: frames i % K == K - 1 are held out for evaluation (0: none)"));
    t.push_back(real_key<float>(
        "data.min_range", [](C& c) -> float& { return c.data.preprocess.min_range; }, 0, 1000, false,
        "m, closer points are dropped"));
    t.push_back(real_key<float>(
        "data.max_range", [](C& c) -> float& { return c.data.preprocess.max_range; }, 0, 10000, true,
        "m, farther points are dropped"));
    t.push_back(real_key<float>(
        "data.min_z", [](C& c) -> float& { return c.data.preprocess.min_z; }, -1000, 1000, false,
        "m, sensor-frame height below which points are dropped"));
    t.push_back(real_key<float>(
        "data.voxel_size", [](C& c) -> float& { return c.data.preprocess.voxel_size; }, 0, 10, true,
        "m, voxel down-sampling of each scan"));
    // sampling
    t.push_back(int_key<int>(
        "sampling.surface_samples", [](C& c) -> int& { return c.sampling.surface_samples; }, 0, 1000,
        "N_S, samples per ray in the +-band_sigmas*s band"));
    t.push_back(int_key<int>(
        "sampling.free_samples", [](C& c) -> int& { return c.sampling.free_samples; }, 0, 1000,
        "N_F, free-space samples per ray"));
    t.push_back(real_key<float>(
        "sampling.band_sigmas", [](C& c) -> float& { return c.sampling.band_sigmas; }, 0, 100, true,
        "half-width of the surface band in units of s (paper: 3)"));
    t.push_back(enum_key<FreeSpaceMode>(
        "sampling.free_mode", [](C& c) -> FreeSpaceMode& { return c.sampling.free_mode; },
        parse_free_space_mode, show_free_mode, "one of uniform depth_ratio",
        "uniform sensor..end point, or SHINE's depth ratio"));
    t.push_back(real_key<float>(
        "sampling.begin_ratio", [](C& c) -> float& { return c.sampling.begin_ratio; }, 0, 0.999999, false,
        "depth_ratio mode: lowest ratio"));
    t.push_back(real_key<float>(
        "sampling.end_dist", [](C& c) -> float& { return c.sampling.end_dist; }, 0, 100, false,
        "m, depth_ratio mode: reach behind the end point"));
    t.push_back(int_key<std::uint64_t>(
        "sampling.seed", [](C& c) -> std::uint64_t& { return c.sampling.seed; }, 0,
        std::numeric_limits<long long>::max(), "sampling seed"));
    // model
    t.push_back(real_key<float>(
        "model.leaf_size", [](C& c) -> float& { return c.model.leaf_size; }, 0.01, 100, false,
        "m, finest voxel"));
    t.push_back(int_key<int>(
        "model.feature_levels", [](C& c) -> int& { return c.model.feature_levels; }, 1, 8,
        "L, octree levels holding features"));
    t.push_back(int_key<int>(
        "model.feature_dim", [](C& c) -> int& { return c.model.feature_dim; }, 1, 64,
        "D, feature dimension"));
    t.push_back(int_key<int>(
        "model.bits", [](C& c) -> int& { return c.model.bits; }, 1, 16, "B, bits per corner"));
    t.push_back(enum_key<FeatureMode>(
        "model.mode", [](C& c) -> FeatureMode& { return c.model.mode; }, parse_mode, show_mode,
        "one of dnmap dnmap-discrete shine vq decomposition-naive", "feature mode"));
    t.push_back(int_key<int>(
        "model.hidden_dim", [](C& c) -> int& { return c.model.hidden_dim; }, 1, 256, "decoder hidden width"));
    t.push_back(real_key<float>(
        "model.sigma", [](C& c) -> float& { return c.model.sigma; }, 0, 10, true,
        "s of Eq. 3 (m); also sets the sampling band"));
    t.push_back(int_key<std::uint64_t>(
        "model.seed", [](C& c) -> std::uint64_t& { return c.model.seed; }, 0,
        std::numeric_limits<long long>::max(), "initialisation seed"));
    t.push_back(bool_key(
        "model.efficient", [](C& c) -> bool& { return c.model.efficient; },
        "Eq. 14 efficient implementation"));
    t.push_back(bool_key(
        "model.half_continuous", [](C& c) -> bool& { return c.model.half_continuous; },
        "baked maps store the continuous embeddings at half precision"));
    t.push_back(enum_key<Interpolation>(
        "model.interpolation", [](C& c) -> Interpolation& { return c.model.interpolation; }, parse_interp,
        show_interp, "one of trilinear smoothstep", "corner interpolation (paper: trilinear)"));
    // train
    t.push_back(int_key<int>(
        "train.iterations", [](C& c) -> int& { return c.train.iterations; }, 0, 100000000,
        "optimisation steps"));
    t.push_back(int_key<int>(
        "train.batch", [](C& c) -> int& { return c.train.batch; }, 1, 10000000, "samples per step"));
    t.push_back(real_key<float>(
        "train.lr", [](C& c) -> float& { return c.train.lr; }, 0, 10, true, "Adam learning rate"));
    t.push_back(int_key<int>(
        "train.lr_drop_iteration", [](C& c) -> int& { return c.train.lr_drop_iteration; }, 0, 100000000,
        "iteration at which lr is multiplied by lr_drop_factor"));
    t.push_back(real_key<float>(
        "train.lr_drop_factor", [](C& c) -> float& { return c.train.lr_drop_factor; }, 0, 1, true,
        "learning-rate decay factor"));
    t.push_back(real_key<float>(
        "train.weight_decay", [](C& c) -> float& { return c.train.weight_decay; }, 0, 1, false,
        "decoder weight decay"));
    t.push_back(real_key<float>(
        "train.eikonal_weight", [](C& c) -> float& { return c.train.eikonal_weight; }, 0, 100, false,
        "Eikonal loss weight (Eq. 5)"));
    t.push_back(bool_key(
        "train.freeze_shared", [](C& c) -> bool& { return c.train.freeze_shared; },
        "freeze decoder and component sets"));
    t.push_back(int_key<int>(
        "train.threads", [](C& c) -> int& { return c.train.threads; }, 0, 1024,
        "OpenMP threads, 0 = default"));
    t.push_back(real_key<float>(
        "train.beta1", [](C& c) -> float& { return c.train.beta1; }, 0, 0.999999, false, "Adam beta1"));
    t.push_back(real_key<float>(
        "train.beta2", [](C& c) -> float& { return c.train.beta2; }, 0, 0.999999, false, "Adam beta2"));
    t.push_back(real_key<float>(
        "train.eps", [](C& c) -> float& { return c.train.eps; }, 0, 1, true, "Adam epsilon"));
    t.push_back(int_key<std::uint64_t>(
        "train.seed", [](C& c) -> std::uint64_t& { return c.train.seed; }, 0,
        std::numeric_limits<long long>::max(), "batch sampling seed"));
    // mesh
    t.push_back(real_key<float>(
        "mesh.resolution", [](C& c) -> float& { return c.mesh.resolution; }, 0, 10, true,
        "m, grid spacing (rounded down to divide the leaf)"));
    t.push_back(enum_key<MeshMethod>(
        "mesh.method", [](C& c) -> MeshMethod& { return c.mesh.method; }, parse_mesh_method, show_mesh_method,
        "one of cubes tetrahedra", "marching cubes or marching tetrahedra (about 3x the triangles)"));
    t.push_back(int_key<int>(
        "mesh.min_component_triangles", [](C& c) -> int& { return c.mesh.min_component_triangles; }, 0,
        100000000, "pieces with fewer triangles are removed"));
    t.push_back(int_key<int>(
        "mesh.block_cells", [](C& c) -> int& { return c.mesh.block_cells; }, 1, 512,
        "cells per block edge (memory bound)"));
    // eval
    t.push_back(int_key<std::size_t>(
        "eval.sample_count", [](C& c) -> std::size_t& { return c.eval.sample_count; }, 1, 1000000000,
        "points sampled on each mesh"));
    t.push_back(real_key<float>(
        "eval.downsample", [](C& c) -> float& { return c.eval.downsample; }, 0, 10, true,
        "m, voxel down-sampling of both clouds"));
    t.push_back(real_key<float>(
        "eval.trunc_acc", [](C& c) -> float& { return c.eval.trunc_acc; }, 0, 1000, true,
        "m, accuracy distances above are dropped"));
    t.push_back(real_key<float>(
        "eval.trunc_com", [](C& c) -> float& { return c.eval.trunc_com; }, 0, 1000, true,
        "m, completion distances are clamped here"));
    t.push_back(real_key<float>(
        "eval.threshold", [](C& c) -> float& { return c.eval.threshold; }, 0, 1000, true,
        "m, precision/recall threshold"));
    t.push_back(real_key<float>(
        "eval.crop_z_margin", [](C& c) -> float& { return c.eval.crop_z_margin; }, 0, 1000, false,
        "m, GT box widening in z before cropping"));
    t.push_back(int_key<std::uint64_t>(
        "eval.seed", [](C& c) -> std::uint64_t& { return c.eval.seed; }, 0,
        std::numeric_limits<long long>::max(), "surface sampling seed"));
    return t;
  }();
  return keys;
}

const KeyImpl& find_key(const std::string& name) {
  for (const auto& k : table())
    if (k.key.name == name) return k;
  std::string known;
  const std::string section = name.substr(0, name.find('.'));
  const std::string prefix = section + ".";
  for (const auto& k : table())
    if (k.key.name.rfind(prefix, 0) == 0) known.append(" ").append(k.key.name, prefix.size());
  if (known.empty())
    throw Error("unknown config section in '" + name + "' (sections: data sampling model train mesh eval)");
  throw Error("unknown config key '" + name + "' (keys of " + section + ":" + known + ")");
}

}  // namespace

const std::vector<ConfigKey>& config_keys() {
  static const std::vector<ConfigKey> keys = [] {
    std::vector<ConfigKey> out;
    for (const auto& k : table()) out.push_back(k.key);
    return out;
  }();
  return keys;
}

void set_config_value(PipelineConfig& config, const std::string& key, const std::string& value) {
  find_key(key).set(config, value);
}

std::string get_config_value(const PipelineConfig& config, const std::string& key) {
  return find_key(key).get(config);
}

void apply_override(PipelineConfig& config, const std::string& assignment) {
  const auto eq = assignment.find('=');
  if (eq == std::string::npos || eq == 0)
    throw Error("--set '" + assignment + "': expected section.key=value");
  set_config_value(config, assignment.substr(0, eq), assignment.substr(eq + 1));
}

namespace {
// The sections of a parsed config; yaml-cpp throws for keys that are no scalar.
void apply_sections(PipelineConfig& config, const YAML::Node& root, const std::string& source) {
  for (const auto& section : root) {
    const std::string sname = section.first.as<std::string>();
    const std::string where = source + ":" + std::to_string(section.first.Mark().line + 1);
    if (!section.second.IsMap()) throw Error(where + ": section '" + sname + "' must be a map of key: value");
    for (const auto& entry : section.second) {
      const std::string key = sname + "." + entry.first.as<std::string>();
      const std::string at = source + ":" + std::to_string(entry.first.Mark().line + 1);
      if (!entry.second.IsScalar()) throw Error(at + ": config key " + key + " needs a single value");
      try {
        set_config_value(config, key, entry.second.as<std::string>());
      } catch (const Error& e) {
        throw Error(at + ": " + e.what());
      }
    }
  }
}
}  // namespace

void apply_yaml(PipelineConfig& config, const std::string& yaml_text, const std::string& source) {
  YAML::Node root;
  try {
    root = YAML::Load(yaml_text);
  } catch (const YAML::Exception& e) {
    throw Error(source + ":" + std::to_string(e.mark.line + 1) + ": malformed YAML: " + e.msg);
  }
  if (root.IsNull()) return;
  if (!root.IsMap()) throw Error(source + ": the top level must be a map of sections");
  try {
    apply_sections(config, root, source);
  } catch (const YAML::Exception& e) {  // a key that is no scalar ("? [a, b]: 1"), an alias of one, ...
    throw Error(source + ":" + std::to_string(e.mark.line + 1) + ": malformed config: " + e.msg);
  }
}

PipelineConfig load_config(const std::filesystem::path& path) {
  std::ifstream in(path);
  if (!in) throw Error("cannot open config file '" + path.string() + "'");
  std::stringstream ss;
  ss << in.rdbuf();
  PipelineConfig c;
  apply_yaml(c, ss.str(), path.string());
  c.validate();
  return c;
}

std::string to_yaml(const PipelineConfig& config) {
  std::string out, section;
  for (const auto& k : table()) {
    const std::string s = k.key.name.substr(0, k.key.name.find('.'));
    if (s != section) {
      out += (section.empty() ? "" : "\n") + s + ":\n";
      section = s;
    }
    std::string line = "  " + k.key.name.substr(s.size() + 1) + ": " + k.get(config);
    if (line.size() < 34) line.resize(34, ' ');
    out += line + "  # " + k.key.help + "; " + k.key.range + "\n";
  }
  return out;
}

std::string markdown_key_table(const std::vector<MarkdownKey>& keys) {
  // A cell holds no '|' (the table's separator) and no line break.
  auto cell = [](std::string text) {
    std::string out;
    for (const char ch : text)
      out += ch == '|' ? std::string("\\|") : ch == '\n' ? std::string(" ") : std::string(1, ch);
    return out;
  };
  std::string out, section;
  for (const auto& k : keys) {
    const std::string s = k.name.substr(0, k.name.find('.'));
    if (s != section) {
      out += (section.empty() ? "" : "\n") + std::string("#### `") + s +
             "`\n\n| key | default | allowed | meaning |\n|---|---|---|---|\n";
      section = s;
    }
    out += "| `" + cell(k.name) + "` | " +
           (k.value.empty() ? std::string("(empty)") : "`" + cell(k.value) + "`") + " | " + cell(k.range) +
           " | " + cell(k.help) + " |\n";
  }
  return out;
}

std::string to_markdown(const PipelineConfig& config) {
  std::vector<MarkdownKey> keys;
  for (const auto& k : table()) keys.push_back({k.key.name, k.get(config), k.key.range, k.key.help});
  return markdown_key_table(keys);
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
