#pragma once
// A small command-line parser shared by the dnmap tools: `--key value`, `--key=value`, `--flag`
// and positionals. Every option a command reads must be declared; anything else is an error.
#include <map>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "dnmap/types.hpp"

namespace dnmap {

class Args {
 public:
  // `flags` take no value; `options` take one. Throws dnmap::Error on an undeclared option.
  Args(int argc, const char* const* argv, const std::set<std::string>& options,
       const std::set<std::string>& flags);

  bool has(const std::string& key) const { return values_.count(key) > 0; }
  bool flag(const std::string& key) const { return flags_.count(key) > 0; }
  std::optional<std::string> get(const std::string& key) const;
  std::string get_or(const std::string& key, const std::string& fallback) const;
  std::string require(const std::string& key) const;
  double get_double(const std::string& key, double fallback) const;
  long long get_int(const std::string& key, long long fallback) const;
  const std::vector<std::string>& positional() const { return positional_; }
  // All --key value pairs in order, for config overrides.
  const std::vector<std::pair<std::string, std::string>>& pairs() const { return pairs_; }

 private:
  std::map<std::string, std::string> values_;
  std::set<std::string> flags_;
  std::vector<std::string> positional_;
  std::vector<std::pair<std::string, std::string>> pairs_;
};

// Parses a whole string as a number, or throws naming `what`.
double parse_double(const std::string& text, const std::string& what);
long long parse_int(const std::string& text, const std::string& what);

}  // namespace dnmap
