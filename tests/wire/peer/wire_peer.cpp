// A reader in its own process for the wire tests: takes tiles from the tile topic until it has
// `--count` regions, decodes each payload's tile envelope, writes the body to
// --out/<x>_<y>_v<tile version>_m<model version>.bin and prints one JSON line.
#include <chrono>
#include <cstdio>
#include <fstream>
#include <map>
#include <utility>

#include <CLI/CLI.hpp>

#include "dnmap/tile_codec.hpp"
#include "dnmap/transport/transport.hpp"

using namespace dnmap;
using namespace std::chrono_literals;

int main(int argc, char** argv) {
  CLI::App app{"Reads tiles from a topic in its own process (wire tests)."};
  std::string vendor_name, profile_dir, topic, out;
  int domain = 0;
  size_t count = 1;
  long long timeout_ms = 30000;
  app.add_option("--vendor", vendor_name)->required();
  app.add_option("--domain", domain)->check(CLI::Range(0, 232));
  app.add_option("--profile-dir", profile_dir)->required();
  app.add_option("--topic", topic)->required();
  app.add_option("--count", count);
  app.add_option("--out", out)->required();
  app.add_option("--timeout-ms", timeout_ms);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }
  try {
    const auto vendor = transport::parse_vendor(vendor_name);
    const auto timeout = std::chrono::milliseconds(timeout_ms);
    auto participant =
        transport::Participant::create(transport::loopback_config(vendor, domain, profile_dir));
    auto reader = participant->create_reader<msg::TileUpdate>(topic, transport::map_qos());
    std::map<std::pair<int32_t, int32_t>, msg::TileUpdate> latest;
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    while (latest.size() < count && std::chrono::steady_clock::now() < deadline) {
      if (auto t = reader.take(100ms)) latest[{t->region_x, t->region_y}] = std::move(*t);
    }
    // Payloads are tile envelopes: decode each (checksums, sizes) and check it names its sample.
    for (const auto& [region, tile] : latest) {
      const DecodedTile decoded = decode_tile(tile.payload);
      if (decoded.header.region_x != tile.region_x || decoded.header.region_y != tile.region_y ||
          decoded.header.tile_version != tile.tile_version ||
          decoded.header.model_version != tile.model_version) {
        throw Error("tile envelope of region " + std::to_string(region.first) + "," +
                    std::to_string(region.second) + " disagrees with its sample");
      }
      std::ofstream f(out + "/" + std::to_string(region.first) + "_" + std::to_string(region.second) + "_v" +
                          std::to_string(tile.tile_version) + "_m" + std::to_string(tile.model_version) +
                          ".bin",
                      std::ios::binary);
      f.write(reinterpret_cast<const char*>(decoded.body.data()),
              static_cast<std::streamsize>(decoded.body.size()));
      if (!f) throw Error("cannot write into " + out);
    }
    std::printf("{\"vendor\": \"%s\", \"received\": %zu, \"expected\": %zu}\n",
                transport::vendor_name(vendor), latest.size(), count);
    return latest.size() == count ? 0 : 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "dnmap_wire_peer: %s\n", e.what());
    return 2;
  }
}
