#pragma once
// Helpers shared by the pipeline tests (datasets, config, mapping).
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <string>

#include "dnmap/types.hpp"

namespace dnmap::test_util {

// The real KITTI frames: $DNMAP_KITTI_DIR, else ../shared/data/kitti-odometry-00 beside the source tree.
inline std::filesystem::path kitti_dir() {
  if (const char* env = std::getenv("DNMAP_KITTI_DIR")) return env;
  return std::filesystem::path(DNMAP_SOURCE_DIR "/../shared/data/kitti-odometry-00");
}

// The message of the dnmap::Error `f` throws, or "" when it throws none.
inline std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

}  // namespace dnmap::test_util
