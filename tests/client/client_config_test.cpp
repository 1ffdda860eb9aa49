// dnmap-client's and dnmap-viewer's keys (client_config.hpp): the DDS set-up and the region geometry,
// spelt as the server spells them, through the one configuration engine.
#include "dnmap/client/client_config.hpp"

#include <gtest/gtest.h>

#include "dnmap/server/server_config.hpp"

namespace dnmap::client {
namespace {

// A client must be told the server's region geometry and DDS set-up: the same key names, the same
// allowed values, the same defaults (the security identity aside: the server's is "server").
TEST(ClientConfig, KeysAreTheServersKeys) {
  const server::ServerConfig server_defaults;
  const ClientConfig client_defaults;
  const auto& server = server::server_config_table();
  for (const auto& e : client_config_table().entries()) {
    ASSERT_TRUE(server.contains(e.info.name)) << e.info.name;
    EXPECT_EQ(server.find(e.info.name).info.range, e.info.range) << e.info.name;
    if (e.info.name == "security.identity") continue;
    EXPECT_EQ(server.get(server_defaults, e.info.name), e.get(client_defaults)) << e.info.name;
  }
}

TEST(ClientConfig, FileThenKeysAndTheMarginBelowHalfTheRegion) {
  ClientConfig c;
  client_config_table().apply_yaml(c, "regions:\n  size: 40\n  margin: 2\ndds:\n  vendor: cyclonedds\n", "c.yaml");
  client_config_table().set(c, "dds.domain", "17");
  EXPECT_EQ(c.region_size, 40.0);
  EXPECT_EQ(c.grid().size(), 40.0);
  EXPECT_EQ(c.dds.vendor, transport::Vendor::cyclonedds);
  EXPECT_EQ(c.dds.domain, 17);
  EXPECT_NO_THROW(c.validate());
  client_config_table().set(c, "regions.margin", "20");
  EXPECT_THROW(c.validate(), Error);
  try {
    client_config_table().set(c, "model.bits", "4");  // a server key, not a client's
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("unknown config section in 'model.bits' (sections: dds security regions)"),
              std::string::npos)
        << e.what();
  }
}

}  // namespace
}  // namespace dnmap::client
