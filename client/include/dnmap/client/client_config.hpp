#pragma once
// The configuration keys of dnmap-client and dnmap-viewer (dnmap/config_table.hpp): the DDS set-up, as
// every DDS program spells it (transport::dds_config_table()), and the server's region geometry. A YAML
// file (--config) and --set set them; the options --vendor, --domain, --region-size, ... stand for them.
#include "dnmap/config_table.hpp"
#include "dnmap/region_grid.hpp"
#include "dnmap/transport/dds_config.hpp"

namespace dnmap::client {

struct ClientConfig {
  transport::DdsOptions dds;
  // The server's regions.size and regions.margin: tiles are keyed by the first, and the second bounds
  // how far beyond its region a tile may answer when neighbouring tiles are blended at a border.
  double region_size = 50.0;
  double region_margin = 3.0;

  RegionGrid grid() const { return RegionGrid(region_size, region_margin); }
  void validate() const;  // the margin below half the region size, as the server's
};

// dds.*, security.dir, security.identity, regions.size, regions.margin.
const ConfigTable<ClientConfig>& client_config_table();

}  // namespace dnmap::client
