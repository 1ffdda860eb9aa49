#pragma once
// The message of the dnmap::Error that `f` throws, or "no error": for tests that check what a refusal says.
#include <functional>
#include <string>

#include "dnmap/types.hpp"

namespace dnmap::testing_support {

inline std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "no error";
}

}  // namespace dnmap::testing_support
