#pragma once
// The paper's storage columns ("Rep.", "Total") beside our own file size, for `dnmap map` and `info`.
#include <nlohmann/json.hpp>
#include <string>

#include "dnmap/baked_map.hpp"

namespace dnmap::cli {

// kB = 1024 bytes throughout.
std::string storage_table(const StorageBreakdown& s);
// One JSON object: rep_kb, total_kb, own_kb and the byte counts behind them.
nlohmann::ordered_json storage_json(const StorageBreakdown& s);

}  // namespace dnmap::cli
