#pragma once
// The one configuration engine of every program: a table of keys "section.key" over a config struct,
// each with its allowed values and its meaning. A key is set from text (a YAML file of sections, or
// `--set section.key=value`), printed back as YAML that reads back to the same config, and listed as
// Markdown (docs/configuration.md). Every program's keys are tables of this one type: `dnmap`'s
// (PipelineConfig, dnmap/config.hpp), `dnmap-server`'s (ServerConfig, which includes the pipeline's), the
// DDS set-up's (transport::dds_config_table()) and, including it, `dnmap-client`'s (ClientConfig) and
// `dnmap-viewer`'s.
//
// Every refusal is a dnmap::Error naming the key, the value and what is allowed, after the file and line
// for YAML:
//   config key model.bits: value '17' is out of range (allowed: integer in [1, 16])
//   unknown config key 'model.bitz' (keys of model: leaf_size feature_levels ...)
//   unknown config section in 'modle.bits' (sections: data sampling ...)
//   my.yaml:3: config key model.leaf_size: ...
// Text values are printable UTF-8 (no control characters) of at most 4096 bytes (or a key's own bound),
// so that any accepted value prints as a YAML scalar that reads back as itself.
#include <cstddef>
#include <filesystem>
#include <functional>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include "dnmap/types.hpp"

namespace dnmap {

struct ConfigKey {
  std::string name;   // "section.key"
  std::string range;  // the allowed values, for people
  std::string help;
};

// One key of a config struct C: `set` reads text (throwing dnmap::Error naming the key), `get` prints
// the value as text that `set` reads back to the same value.
template <class C>
struct ConfigEntry {
  ConfigKey info;
  std::function<void(C&, const std::string&)> set;
  std::function<std::string(const C&)> get;
};

// ---- The text rules every table shares (config_table.cpp). ----
namespace config_text {
// "config key K: value 'V' is out of range (allowed: R)"; V shown escaped and cut at 80 characters.
[[noreturn]] void refuse(const std::string& key, const std::string& value, const std::string& allowed);
double read_real(const std::string& key, const std::string& text);
long long read_int(const std::string& key, const std::string& text);
bool read_bool(const std::string& key, const std::string& text);  // true|false (also yes/no, on/off, 1/0)
// Throws unless `text` is printable UTF-8 of at most `max_bytes` (and not empty when `required`).
void check_text(const std::string& key, const std::string& text, bool required, std::size_t max_bytes);
// The shortest text that reads back as the same value (as a float when `single`: 0.05, not 0.0500000007).
std::string format_real(double v, bool single);
// `text` as a YAML scalar that reads back as itself: plain when that is safe, else double-quoted.
std::string yaml_scalar(const std::string& text);

// The "section.key: value" pairs of a YAML document of sections, in order. Malformed YAML, a top level
// or section that is no map, a value that is no scalar: a dnmap::Error naming `source` and the line.
struct YamlEntry {
  std::string key, value;
  int line = 0;
};
std::vector<YamlEntry> read_yaml_entries(const std::string& yaml_text, const std::string& source);
std::string read_file(const std::filesystem::path& path);
// The section of "section.key".
std::string section_of(const std::string& name);
// The error for a name no key has: the section's keys, or the sections when the section is unknown.
std::string unknown_key(const std::string& name, const std::vector<ConfigKey>& keys);
// Throws when two keys share a name or a section's keys are not together (the printer groups them).
void check_table(const std::vector<ConfigKey>& keys);
// Every key with its value, by section, the meaning and the allowed values as a comment.
std::string yaml_document(const std::vector<ConfigKey>& keys, const std::vector<std::string>& values);
}  // namespace config_text

struct MarkdownKey {
  std::string name, value, range, help;
};
// Keys named "section.key", in order, as one table per section (key, value, allowed, meaning).
std::string markdown_key_table(const std::vector<MarkdownKey>& keys);

template <class C>
class ConfigTable {
 public:
  ConfigTable() = default;
  explicit ConfigTable(std::vector<ConfigEntry<C>> entries) : entries_(std::move(entries)) { check(); }

  // The keys of another table over a member of C, after these (dnmap-server's mapping sections are the
  // pipeline's keys over ServerConfig::mapping).
  template <class Part>
  ConfigTable& include(const ConfigTable<Part>& other, Part C::*member) {
    for (const auto& e : other.entries())
      entries_.push_back({e.info, [set = e.set, member](C& c, const std::string& t) { set(c.*member, t); },
                          [get = e.get, member](const C& c) { return get(c.*member); }});
    check();
    return *this;
  }

  // More keys of C's own, after these.
  ConfigTable& add(std::vector<ConfigEntry<C>> more) {
    for (auto& e : more) entries_.push_back(std::move(e));
    check();
    return *this;
  }

  const std::vector<ConfigEntry<C>>& entries() const { return entries_; }
  std::vector<ConfigKey> keys() const {
    std::vector<ConfigKey> out;
    for (const auto& e : entries_) out.push_back(e.info);
    return out;
  }
  bool contains(const std::string& name) const {
    for (const auto& e : entries_)
      if (e.info.name == name) return true;
    return false;
  }
  const ConfigEntry<C>& find(const std::string& name) const {
    for (const auto& e : entries_)
      if (e.info.name == name) return e;
    throw Error(config_text::unknown_key(name, keys()));
  }

  void set(C& config, const std::string& name, const std::string& value) const { find(name).set(config, value); }
  std::string get(const C& config, const std::string& name) const { return find(name).get(config); }
  // "section.key=value".
  void apply_override(C& config, const std::string& assignment) const {
    const auto eq = assignment.find('=');
    if (eq == std::string::npos || eq == 0)
      throw Error("--set '" + assignment + "': expected section.key=value");
    set(config, assignment.substr(0, eq), assignment.substr(eq + 1));
  }
  // A YAML document of sections on top of `config`; `source` names it in errors.
  void apply_yaml(C& config, const std::string& yaml_text, const std::string& source) const {
    apply_entries(config, config_text::read_yaml_entries(yaml_text, source), source);
  }
  // The entries of a document already read (config_text::read_yaml_entries), so that one reading serves
  // several tables (the config fuzzer's three).
  void apply_entries(C& config, const std::vector<config_text::YamlEntry>& entries, const std::string& source) const {
    for (const auto& e : entries) {
      try {
        set(config, e.key, e.value);
      } catch (const Error& error) {
        throw Error(source + ":" + std::to_string(e.line) + ": " + error.what());
      }
    }
  }
  void apply_file(C& config, const std::filesystem::path& path) const {
    apply_yaml(config, config_text::read_file(path), path.string());
  }
  std::string to_yaml(const C& config) const {
    std::vector<std::string> values;
    for (const auto& e : entries_) values.push_back(e.get(config));
    return config_text::yaml_document(keys(), values);
  }
  std::vector<MarkdownKey> markdown_keys(const C& config) const {
    std::vector<MarkdownKey> out;
    for (const auto& e : entries_) out.push_back({e.info.name, e.get(config), e.info.range, e.info.help});
    return out;
  }

 private:
  void check() const { config_text::check_table(keys()); }
  std::vector<ConfigEntry<C>> entries_;
};

// ---- Key makers. `field` is a member pointer or a callable C& -> T& (a nested field). ----
namespace config_detail {
template <class C, class F>
decltype(auto) field_of(const F& field, C& c) {
  return std::invoke(field, c);
}
template <class C, class F>
using FieldType = std::remove_cvref_t<std::invoke_result_t<const F&, C&>>;
}  // namespace config_detail

enum class Lower { closed, open };

// A real in [lo, hi] ((lo, hi] when `lower` is open); `range` replaces the printed bounds when given.
template <class C, class F>
ConfigEntry<C> real_key(std::string name, F field, double lo, double hi, Lower lower, std::string help,
                        std::string range = "") {
  using T = config_detail::FieldType<C, F>;
  constexpr bool single = std::is_same_v<T, float>;
  if (range.empty())
    range = std::string(lower == Lower::open ? "(" : "[") + config_text::format_real(lo, single) + ", " +
            config_text::format_real(hi, single) + "]";
  ConfigEntry<C> e{{name, range, std::move(help)}, nullptr, nullptr};
  e.set = [name, field, lo, hi, lower, range](C& c, const std::string& text) {
    const double v = config_text::read_real(name, text);
    if (!(v >= lo && v <= hi) || (lower == Lower::open && v == lo)) config_text::refuse(name, text, range);
    config_detail::field_of(field, c) = static_cast<T>(v);
  };
  e.get = [field](const C& c) {
    return config_text::format_real(static_cast<double>(config_detail::field_of(field, const_cast<C&>(c))),
                                    single);
  };
  return e;
}

template <class C, class F>
ConfigEntry<C> int_key(std::string name, F field, long long lo, long long hi, std::string help) {
  using T = config_detail::FieldType<C, F>;
  const std::string range = "integer in [" + std::to_string(lo) + ", " + std::to_string(hi) + "]";
  ConfigEntry<C> e{{name, range, std::move(help)}, nullptr, nullptr};
  e.set = [name, field, lo, hi, range](C& c, const std::string& text) {
    const long long v = config_text::read_int(name, text);
    if (v < lo || v > hi) config_text::refuse(name, text, range);
    config_detail::field_of(field, c) = static_cast<T>(v);
  };
  e.get = [field](const C& c) { return std::to_string(config_detail::field_of(field, const_cast<C&>(c))); };
  return e;
}

template <class C, class F>
ConfigEntry<C> bool_key(std::string name, F field, std::string help) {
  ConfigEntry<C> e{{name, "true | false", std::move(help)}, nullptr, nullptr};
  e.set = [name, field](C& c, const std::string& text) {
    config_detail::field_of(field, c) = config_text::read_bool(name, text);
  };
  e.get = [field](const C& c) {
    return std::string(config_detail::field_of(field, const_cast<C&>(c)) ? "true" : "false");
  };
  return e;
}

// Free text (a path, a name, a topic): printable UTF-8; `required`: not empty; at most `max_bytes`.
struct TextRule {
  std::string range = "text";
  bool required = false;
  std::size_t max_bytes = 4096;
};
template <class C, class F>
ConfigEntry<C> text_key(std::string name, F field, std::string help, TextRule rule = {}) {
  ConfigEntry<C> e{{name, rule.range, std::move(help)}, nullptr, nullptr};
  e.set = [name, field, rule](C& c, const std::string& text) {
    config_text::check_text(name, text, rule.required, rule.max_bytes);
    config_detail::field_of(field, c) = text;
  };
  e.get = [field](const C& c) { return std::string(config_detail::field_of(field, const_cast<C&>(c))); };
  return e;
}

// One of a few names: a string field, or an enum with its parser (throwing for unknown names) and printer.
template <class C, class F>
ConfigEntry<C> choice_key(std::string name, F field, const std::vector<std::string>& choices, std::string help) {
  std::string range;
  for (const auto& choice : choices) range += (range.empty() ? "" : " | ") + choice;
  ConfigEntry<C> e{{name, range, std::move(help)}, nullptr, nullptr};
  e.set = [name, field, choices, range](C& c, const std::string& text) {
    for (const auto& choice : choices)
      if (text == choice) {
        config_detail::field_of(field, c) = text;
        return;
      }
    config_text::refuse(name, text, range);
  };
  e.get = [field](const C& c) { return std::string(config_detail::field_of(field, const_cast<C&>(c))); };
  return e;
}
template <class C, class F, class E>
ConfigEntry<C> enum_key(std::string name, F field, E (*parse)(const std::string&), std::string (*show)(E),
                        const std::vector<E>& values, std::string help) {
  std::string range;
  for (const E v : values) range += (range.empty() ? "" : " | ") + show(v);
  ConfigEntry<C> e{{name, range, std::move(help)}, nullptr, nullptr};
  e.set = [name, field, parse, range](C& c, const std::string& text) {
    try {
      config_detail::field_of(field, c) = parse(text);
    } catch (const Error&) {
      config_text::refuse(name, text, range);
    }
  };
  e.get = [field, show](const C& c) { return show(config_detail::field_of(field, const_cast<C&>(c))); };
  return e;
}

}  // namespace dnmap
