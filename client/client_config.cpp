#include "dnmap/client/client_config.hpp"

namespace dnmap::client {

void ClientConfig::validate() const {
  check_region_keys(region_size, region_margin);
}

const ConfigTable<ClientConfig>& client_config_table() {
  using C = ClientConfig;
  static const ConfigTable<C> table =
      ConfigTable<C>()
          .include(transport::dds_config_table(), &C::dds)
          .add({real_key<C>("regions.size", &C::region_size, 1.0, 10000.0, Lower::open,
                            "the server's regions.size: tiles are keyed by it (m)"),
                real_key<C>("regions.margin", &C::region_margin, 0.0, 5000.0, Lower::closed,
                            "the server's regions.margin: tiles are blended across borders over +-margin/2 (m)",
                            "[0, regions.size / 2)")});
  return table;
}

}  // namespace dnmap::client
