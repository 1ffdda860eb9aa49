#include "dnmap/parse.hpp"

#include <cerrno>
#include <cstdlib>

namespace dnmap {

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
