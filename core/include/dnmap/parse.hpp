#pragma once
// Numbers from configuration text: the whole string must be the number.
#include <string>

#include "dnmap/types.hpp"

namespace dnmap {

// Throw dnmap::Error naming `what` when `text` is not wholly a (finite-range) number.
double parse_double(const std::string& text, const std::string& what);
long long parse_int(const std::string& text, const std::string& what);

}  // namespace dnmap
