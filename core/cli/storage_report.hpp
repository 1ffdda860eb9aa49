#pragma once
// The paper's storage columns ("Rep.", "Total") beside our own file size, for `dnmap map` and `info`.
#include <string>

#include "dnmap/baked_map.hpp"

namespace dnmap::cli {

// kB = 1024 bytes throughout.
std::string storage_table(const StorageBreakdown& s);
// One JSON object: rep_kb, total_kb, own_kb and the byte counts behind them.
std::string storage_json(const StorageBreakdown& s);

}  // namespace dnmap::cli
