#pragma once
// A procedural city with exact ground truth, standing in for MaiCity: a grid of streets with kerbs and
// raised sidewalks, blocks of buildings with facade relief, parks, parked cars, street furniture.
#include <cstdint>
#include <vector>

#include "dnmap/mesh.hpp"

namespace dnmap {

struct CityConfig {
  uint64_t seed = 1;
  int blocks_x = 3, blocks_y = 3;  // blocks between the streets; streets = blocks + 1 each way
  double lot_size = 30.0;          // side of a block inside its sidewalks, metres
  double road_width = 12.0;        // kerb to kerb
  double sidewalk_width = 3.0;
  double kerb_height = 0.15;
  double margin = 5.0;  // verge beyond the outer sidewalks, closed by a perimeter wall
  int min_floors = 2, max_floors = 9;
  double floor_height = 3.0;
  double park_fraction = 0.12;     // share of blocks that are parks (trees, fence, benches)
  double parking_fraction = 0.55;  // share of parking slots along the kerbs holding a car
  double furniture_spacing = 7.0;  // metres between tree / light / sign slots on the sidewalks
  double max_edge = 1.0;           // large flat faces are tiled no coarser than this (metres)

  // Throws dnmap::Error naming the field and its allowed range.
  void validate() const;
  // Distance between neighbouring street centrelines.
  double pitch() const { return lot_size + 2.0 * sidewalk_width + road_width; }
};

// The drivable network: straight streets on a grid, all at z = 0 (the road surface).
struct StreetGrid {
  std::vector<double> x_streets;  // x of the streets running along y, ascending
  std::vector<double> y_streets;  // y of the streets running along x, ascending
  double road_width = 0.0;
};

struct City {
  TriangleMesh mesh;  // outward-wound; the road surface is z = 0
  Aabb bounds;
  StreetGrid streets;
};

// Deterministic for a given config (seed included), on any platform.
City generate_city(const CityConfig& config);

}  // namespace dnmap
