#pragma once
// An assembler that already holds a stream's shared model as version 1 (the model its tiles name).
#include <string>
#include <vector>

#include "../core/growing_map.hpp"
#include "dnmap/client/tile_assembler.hpp"

namespace dnmap::testing_support {

inline client::TileAssembler assembler_with_model(const Stream& stream) {
  client::TileAssembler a;
  std::vector<std::string> errors;
  a.add_model(1, stream.shared, errors);
  return a;
}

}  // namespace dnmap::testing_support
