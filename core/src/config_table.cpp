#include "dnmap/config_table.hpp"

#include <yaml-cpp/yaml.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <set>
#include <sstream>

#include "dnmap/parse.hpp"

namespace dnmap {
namespace config_text {
namespace {

// `text` for an error message: control characters and bytes that are no UTF-8 escaped, cut at 80.
std::string shown(const std::string& text) {
  std::string out;
  for (const char ch : text.substr(0, 80)) {
    const auto u = static_cast<unsigned char>(ch);
    if (u < 0x20 || u == 0x7f || u >= 0x80) {
      char buf[8];
      std::snprintf(buf, sizeof(buf), "\\x%02x", u);
      out += buf;
    } else {
      out += ch;
    }
  }
  if (text.size() > 80) out += "...";
  return out;
}

// The code point of the UTF-8 sequence at text[i] (advancing i), or -1 when the bytes are no UTF-8
// (overlong forms, surrogates and values beyond U+10FFFF included).
long next_code_point(const std::string& text, std::size_t& i) {
  const auto byte = [&](std::size_t k) { return static_cast<unsigned char>(text[k]); };
  const unsigned char lead = byte(i);
  int extra = 0;
  long cp = 0;
  if (lead < 0x80) {
    ++i;
    return lead;
  } else if ((lead & 0xe0) == 0xc0) {
    extra = 1, cp = lead & 0x1f;
  } else if ((lead & 0xf0) == 0xe0) {
    extra = 2, cp = lead & 0x0f;
  } else if ((lead & 0xf8) == 0xf0) {
    extra = 3, cp = lead & 0x07;
  } else {
    return -1;
  }
  if (i + extra >= text.size()) return -1;
  for (int k = 1; k <= extra; ++k) {
    if ((byte(i + k) & 0xc0) != 0x80) return -1;
    cp = (cp << 6) | (byte(i + k) & 0x3f);
  }
  static constexpr long kMin[] = {0, 0x80, 0x800, 0x10000};
  if (cp < kMin[extra] || cp > 0x10ffff || (cp >= 0xd800 && cp <= 0xdfff)) return -1;
  i += static_cast<std::size_t>(extra) + 1;
  return cp;
}

}  // namespace

void refuse(const std::string& key, const std::string& value, const std::string& allowed) {
  throw Error("config key " + key + ": value '" + shown(value) + "' is out of range (allowed: " + allowed + ")");
}

double read_real(const std::string& key, const std::string& text) {
  const double v = parse_double(text, "config key " + key);
  if (!std::isfinite(v)) refuse(key, text, "a finite number");
  return v;
}

long long read_int(const std::string& key, const std::string& text) {
  return parse_int(text, "config key " + key);
}

bool read_bool(const std::string& key, const std::string& text) {
  if (text == "true" || text == "yes" || text == "on" || text == "1") return true;
  if (text == "false" || text == "no" || text == "off" || text == "0") return false;
  refuse(key, text, "true | false");
}

void check_text(const std::string& key, const std::string& text, bool required, std::size_t max_bytes) {
  if (required && text.empty()) throw Error("config key " + key + ": needs a value");
  if (text.size() > max_bytes)
    throw Error("config key " + key + ": value of " + std::to_string(text.size()) + " bytes (at most " +
                std::to_string(max_bytes) + ")");
  for (std::size_t i = 0; i < text.size();) {
    const std::size_t at = i;
    const long cp = next_code_point(text, i);
    if (cp < 0)
      throw Error("config key " + key + ": value '" + shown(text) + "' is not UTF-8 text (byte " +
                  std::to_string(at) + ")");
    // C0 and C1 controls, DEL, and the line and paragraph separators YAML may read as line breaks.
    if (cp < 0x20 || (cp >= 0x7f && cp <= 0x9f) || cp == 0x2028 || cp == 0x2029 || cp == 0xfeff)
      throw Error("config key " + key + ": value '" + shown(text) + "' holds a control character (byte " +
                  std::to_string(at) + ")");
  }
}

std::string format_real(double v, bool single) {
  char buf[64];
  for (int precision = 6; precision <= 17; ++precision) {
    std::snprintf(buf, sizeof(buf), "%.*g", precision, v);
    const double back = std::strtod(buf, nullptr);
    if (single ? static_cast<float>(back) == static_cast<float>(v) : back == v) break;
  }
  return buf;
}

std::string yaml_scalar(const std::string& text) {
  const auto safe_lead = [](char c) {
    return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' || c == '.' ||
           c == '/';
  };
  const auto safe = [&](char c) { return safe_lead(c) || c == '-' || c == '+' || c == '@'; };
  bool plain = !text.empty() && text != "null" && text != "Null" && text != "NULL";
  if (plain) {
    // "-1", "-x": a sign before a safe character, never "- " (a sequence) or "-" alone.
    plain = safe_lead(text[0]) || (text[0] == '-' && text.size() > 1 && safe_lead(text[1]));
    for (std::size_t i = 1; plain && i < text.size(); ++i) plain = safe(text[i]);
  }
  if (plain) return text;
  std::string out = "\"";
  for (const char ch : text) {
    if (ch == '"' || ch == '\\') out += '\\';
    out += ch;
  }
  return out + "\"";
}

std::vector<YamlEntry> read_yaml_entries(const std::string& yaml_text, const std::string& source) {
  const auto at = [&](const YAML::Mark& mark) { return source + ":" + std::to_string(mark.line + 1) + ": "; };
  YAML::Node root;
  try {
    root = YAML::Load(yaml_text);
  } catch (const YAML::Exception& e) {
    throw Error(at(e.mark) + "malformed YAML: " + e.msg);
  }
  std::vector<YamlEntry> out;
  if (!root || root.IsNull()) return out;
  if (!root.IsMap()) throw Error(source + ": the top level must be a map of sections");
  try {
    for (const auto& section : root) {
      const std::string name = section.first.as<std::string>();
      if (!section.second.IsMap())
        throw Error(at(section.first.Mark()) + "section '" + name + "' must be a map of key: value");
      for (const auto& entry : section.second) {
        const std::string key = name + "." + entry.first.as<std::string>();
        if (!entry.second.IsScalar())
          throw Error(at(entry.first.Mark()) + "config key " + key + " needs a single value");
        out.push_back({key, entry.second.as<std::string>(), entry.first.Mark().line + 1});
      }
    }
  } catch (const YAML::Exception& e) {  // a key that is no scalar ("? [a, b]: 1"), an alias of one, ...
    throw Error(at(e.mark) + "malformed config: " + e.msg);
  }
  return out;
}

std::string read_file(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error("cannot open config file '" + path.string() + "'");
  std::stringstream text;
  text << in.rdbuf();
  if (in.bad()) throw Error("cannot read config file '" + path.string() + "'");
  return text.str();
}

std::string section_of(const std::string& name) {
  return name.substr(0, name.find('.'));
}

std::string unknown_key(const std::string& name, const std::vector<ConfigKey>& keys) {
  const std::string section = section_of(name);
  std::string known, sections, last;
  for (const auto& k : keys) {
    const std::string s = section_of(k.name);
    if (s == section) known.append(" ").append(k.name, s.size() + 1);
    if (s != last) sections.append(" ").append(s), last = s;
  }
  if (known.empty())
    return "unknown config section in '" + shown(name) + "' (sections:" + sections + ")";
  return "unknown config key '" + shown(name) + "' (keys of " + section + ":" + known + ")";
}

void check_table(const std::vector<ConfigKey>& keys) {
  std::set<std::string> names, closed;
  std::string current;
  for (const auto& k : keys) {
    if (k.name.find('.') == std::string::npos || !names.insert(k.name).second)
      throw Error("config table: key '" + k.name + "' is no section.key or is there twice");
    const std::string s = section_of(k.name);
    if (s != current) {
      if (!closed.insert(current).second || closed.count(s))
        throw Error("config table: the keys of section '" + s + "' are not together");
      current = s;
    }
  }
}

std::string yaml_document(const std::vector<ConfigKey>& keys, const std::vector<std::string>& values) {
  std::string out, section;
  for (std::size_t i = 0; i < keys.size(); ++i) {
    const std::string s = section_of(keys[i].name);
    if (s != section) {
      out += (section.empty() ? "" : "\n") + s + ":\n";
      section = s;
    }
    std::string line = "  " + keys[i].name.substr(s.size() + 1) + ": " + yaml_scalar(values[i]);
    if (line.size() < 34) line.resize(34, ' ');
    out += line + "  # " + keys[i].help + "; " + keys[i].range + "\n";
  }
  return out;
}

}  // namespace config_text

std::string markdown_key_table(const std::vector<MarkdownKey>& keys) {
  // A cell holds no '|' (the table's separator) and no line break.
  auto cell = [](const std::string& text) {
    std::string out;
    for (const char ch : text)
      out += ch == '|' ? std::string("\\|") : ch == '\n' ? std::string(" ") : std::string(1, ch);
    return out;
  };
  std::string out, section;
  for (const auto& k : keys) {
    const std::string s = config_text::section_of(k.name);
    if (s != section) {
      out.append(section.empty() ? "" : "\n").append("#### `").append(s);
      out.append("`\n\n| key | default | allowed | meaning |\n|---|---|---|---|\n");
      section = s;
    }
    const std::string value = k.value.empty() ? std::string("(empty)") : std::string("`").append(cell(k.value)).append("`");
    out.append("| `").append(cell(k.name)).append("` | ").append(value).append(" | ");
    out.append(cell(k.range)).append(" | ").append(cell(k.help)).append(" |\n");
  }
  return out;
}

}  // namespace dnmap
