#include "dnmap/args.hpp"

#include <cerrno>
#include <cstdlib>

namespace dnmap {

Args::Args(int argc, const char* const* argv, const std::set<std::string>& options,
           const std::set<std::string>& flags) {
  for (int i = 0; i < argc; ++i) {
    std::string a = argv[i];
    if (a.size() > 2 && a.rfind("--", 0) == 0) {
      std::string key = a.substr(2), value;
      const auto eq = key.find('=');
      const bool inline_value = eq != std::string::npos;
      if (inline_value) {
        value = key.substr(eq + 1);
        key = key.substr(0, eq);
      }
      if (flags.count(key)) {
        if (inline_value) throw Error("option --" + key + " takes no value");
        flags_.insert(key);
        continue;
      }
      if (!options.count(key)) throw Error("unknown option --" + key + " (see --help)");
      if (!inline_value) {
        if (i + 1 >= argc) throw Error("option --" + key + " needs a value");
        value = argv[++i];
      }
      values_[key] = value;
      pairs_.emplace_back(key, value);
    } else {
      positional_.push_back(a);
    }
  }
}

std::optional<std::string> Args::get(const std::string& key) const {
  auto it = values_.find(key);
  if (it == values_.end()) return std::nullopt;
  return it->second;
}

std::string Args::get_or(const std::string& key, const std::string& fallback) const {
  return get(key).value_or(fallback);
}

std::string Args::require(const std::string& key) const {
  auto v = get(key);
  if (!v) throw Error("missing required option --" + key);
  return *v;
}

double Args::get_double(const std::string& key, double fallback) const {
  auto v = get(key);
  return v ? parse_double(*v, "--" + key) : fallback;
}

long long Args::get_int(const std::string& key, long long fallback) const {
  auto v = get(key);
  return v ? parse_int(*v, "--" + key) : fallback;
}

double parse_double(const std::string& text, const std::string& what) {
  errno = 0;
  char* end = nullptr;
  const double v = std::strtod(text.c_str(), &end);
  if (text.empty() || end != text.c_str() + text.size() || errno == ERANGE)
    throw Error(what + ": '" + text + "' is not a number");
  return v;
}

long long parse_int(const std::string& text, const std::string& what) {
  errno = 0;
  char* end = nullptr;
  const long long v = std::strtoll(text.c_str(), &end, 10);
  if (text.empty() || end != text.c_str() + text.size() || errno == ERANGE)
    throw Error(what + ": '" + text + "' is not an integer");
  return v;
}

}  // namespace dnmap
