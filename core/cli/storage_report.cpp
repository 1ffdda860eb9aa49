#include "storage_report.hpp"

#include <cmath>
#include <cstdio>

namespace dnmap::cli {

namespace {
double kb(std::size_t bytes) {
  return static_cast<double>(bytes) / 1024.0;
}
}  // namespace

std::string storage_table(const StorageBreakdown& s) {
  char buf[1024];
  std::snprintf(
      buf, sizeof(buf),
      "storage     %zu voxels, %zu corner rows\n"
      "  Rep.      %10.1f kB  (codes %.1f, component sets %.1f, continuous %.1f, features %.1f)\n"
      "  Total     %10.1f kB  (Rep. + %.1f kB of 8-byte Morton codes, the paper's count)\n"
      "  own file  %10.1f kB  (%.1f%% of Total; decoder %.1f kB included)\n"
      "            codes %.1f, continuous %.1f (%s), features %.1f, decoder + components %.1f, octree %.1f kB\n",
      s.voxels, s.corners, kb(s.rep_bytes), kb(s.code_bytes), kb(s.component_bytes), kb(s.continuous_bytes),
      kb(s.feature_bytes), kb(s.total_bytes), kb(s.octree_bytes), kb(s.own_bytes),
      s.total_bytes ? 100.0 * static_cast<double>(s.own_bytes) / static_cast<double>(s.total_bytes) : 0.0,
      kb(s.decoder_bytes), kb(s.own_code_bytes), kb(s.own_continuous_bytes),
      s.own_continuous_bytes && s.own_continuous_bytes * 2 == s.continuous_bytes ? "half precision" : "float32",
      kb(s.own_feature_bytes), kb(s.own_model_bytes), kb(s.own_octree_bytes));
  return buf;
}

nlohmann::ordered_json storage_json(const StorageBreakdown& s) {
  const auto kb3 = [](size_t bytes) { return std::round(kb(bytes) * 1000) / 1000; };
  return {{"rep_kb", kb3(s.rep_bytes)},
          {"total_kb", kb3(s.total_bytes)},
          {"own_kb", kb3(s.own_bytes)},
          {"rep_bytes", s.rep_bytes},
          {"total_bytes", s.total_bytes},
          {"own_bytes", s.own_bytes},
          {"code_bytes", s.code_bytes},
          {"component_bytes", s.component_bytes},
          {"continuous_bytes", s.continuous_bytes},
          {"feature_bytes", s.feature_bytes},
          {"octree_bytes", s.octree_bytes},
          {"decoder_bytes", s.decoder_bytes},
          {"voxels", s.voxels},
          {"corners", s.corners},
          {"own_parts",
           {{"codes", s.own_code_bytes},
            {"continuous", s.own_continuous_bytes},
            {"features", s.own_feature_bytes},
            {"decoder_and_components", s.own_model_bytes},
            {"octree", s.own_octree_bytes}}}};
}

}  // namespace dnmap::cli
