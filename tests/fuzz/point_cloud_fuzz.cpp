// libFuzzer: the scan readers of a folder of PCD or PLY scans (PCL's readers behind read_point_cloud) on
// the same bytes, as .pcd and as .ply. Bad input must be refused with a dnmap::Error; an accepted scan
// holds finite points only.
#include <cstdlib>

#include "dnmap/dataset.hpp"
#include "fuzz_file.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  for (const char* ext : {".pcd", ".ply"}) {
    const auto path = dnmap::fuzz::input_file(ext, data, size);
    try {
      size_t dropped = 0;
      for (const auto& p : dnmap::read_point_cloud(path, &dropped))
        if (!p.allFinite()) std::abort();
    } catch (const dnmap::Error&) {
    }
  }
  return 0;
}
