#include "dnmap/server/server_config.hpp"

#include <gtest/gtest.h>

namespace dnmap::server {
namespace {

TEST(ServerConfig, YamlAndOverridesReachServerAndPipelineKeys) {
  ServerConfig c;
  apply_server_yaml(c,
                    "server:\n  store: /tmp/x.db\nregions:\n  size: 40\n  margin: 2.5\n"
                    "dds:\n  vendor: cyclonedds\n  domain: 7\nmodel:\n  bits: 6\ntrain:\n  batch: 1024\n",
                    "test.yaml");
  set_server_value(c, "update.iterations", "55");
  EXPECT_EQ(c.store, "/tmp/x.db");
  EXPECT_DOUBLE_EQ(c.region_size, 40.0);
  EXPECT_DOUBLE_EQ(c.region_margin, 2.5);
  EXPECT_EQ(c.vendor, "cyclonedds");
  EXPECT_EQ(c.domain, 7);
  EXPECT_EQ(c.mapping.model.bits, 6);
  EXPECT_EQ(c.mapping.train.batch, 1024);
  EXPECT_EQ(c.update_iterations, 55);
  c.validate();
  // The effective configuration, the pipeline's sections included, reads back to the same values.
  ServerConfig d;
  const std::string yaml = to_yaml(c);
  apply_server_yaml(d, yaml, "round trip");
  EXPECT_EQ(to_yaml(d), yaml);
  EXPECT_EQ(d.store, c.store);
  EXPECT_EQ(d.update_iterations, 55);
  EXPECT_EQ(d.mapping.model.bits, 6);
  EXPECT_EQ(d.mapping.train.batch, 1024);
}

// The store's integrity check may be turned off with 0, as its help says; below 0 is refused.
TEST(ServerConfig, StoreCheckTakesZeroForOff) {
  ServerConfig c;
  set_server_value(c, "server.store_check_s", "0");
  EXPECT_EQ(c.store_check_s, 0.0);
  set_server_value(c, "server.store_check_s", "2.5");
  EXPECT_EQ(c.store_check_s, 2.5);
  EXPECT_THROW(set_server_value(c, "server.store_check_s", "-0.5"), Error);
  EXPECT_THROW(set_server_value(c, "server.store_check_s", "3601"), Error);
}

TEST(ServerConfig, ErrorsNameTheKeyAndRange) {
  ServerConfig c;
  auto message = [&](const std::string& key, const std::string& value) {
    try {
      set_server_value(c, key, value);
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(message("dds.vendor", "opensplice").find("dds.vendor"), std::string::npos);
  EXPECT_NE(message("dds.domain", "999").find("[-1, 232]"), std::string::npos);
  EXPECT_NE(message("regions.size", "-1").find("regions.size"), std::string::npos);
  EXPECT_NE(message("server.colour", "red").find("unknown config key 'server.colour' (keys of server: id store"),
            std::string::npos);
  EXPECT_NE(message("servr.id", "x").find("unknown config section in 'servr.id' (sections: server dds"),
            std::string::npos);
  EXPECT_NE(message("server.id", "").find("server.id: needs a value"), std::string::npos);
  EXPECT_NE(message("limits.max_points", "1.5").find("limits.max_points"), std::string::npos);
  EXPECT_NE(message("model.bits", "99").find("model.bits"), std::string::npos);
  EXPECT_NE(message("update.iterations", "ten").find("update.iterations"), std::string::npos);
  ServerConfig m;
  set_server_value(m, "regions.margin", "30");
  EXPECT_THROW(m.validate(), Error);  // margin must stay below half the region size
  EXPECT_THROW(apply_server_yaml(m, "regions: [1, 2]\n", "bad.yaml"), Error);
  try {
    apply_server_yaml(m, "regions:\n  size: 10\n  bogus: 1\n", "bad.yaml");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("bad.yaml:3"), std::string::npos) << e.what();
  }
}

TEST(ServerConfig, SecurityKeys) {
  ServerConfig c;
  EXPECT_FALSE(c.security);  // off unless asked for
  apply_server_yaml(c, "security:\n  enabled: true\n  dir: /etc/dnmap/pki\n  identity: server_b\n", "s.yaml");
  EXPECT_TRUE(c.security);
  EXPECT_EQ(c.security_dir, "/etc/dnmap/pki");
  EXPECT_EQ(c.security_identity, "server_b");
  c.validate();
  EXPECT_NE(to_yaml(c).find("  enabled: true"), std::string::npos);
  try {
    set_server_value(c, "security.enabled", "maybe");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("security.enabled: value 'maybe' is out of range (allowed: true | false)"),
              std::string::npos)
        << e.what();
  }
  ServerConfig no_dir;
  set_server_value(no_dir, "security.enabled", "true");
  try {
    no_dir.validate();
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("security.dir"), std::string::npos) << e.what();
  }
}

// A key that is no scalar made yaml-cpp throw its own exception past apply_server_yaml (dnmap-server then
// reported an "internal error"); it is a malformed config naming the file and line.
TEST(ServerConfig, KeysThatAreNoScalarsAreMalformedConfigs) {
  for (const std::string text : {"? [server]\n: {id: x}\n", "server:\n  ? {id: 1}\n  : x\n"}) {
    ServerConfig c;
    try {
      apply_server_yaml(c, text, "bad.yaml");
      ADD_FAILURE() << "accepted: " << text;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("bad.yaml:"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("malformed config"), std::string::npos) << e.what();
    }
  }
}

}  // namespace
}  // namespace dnmap::server

namespace dnmap::server {
namespace {

// shards.* (docs/scaling.md): the list must name this server, ids must be sound, the authority a shard;
// the two-host example in deploy/shards reads and validates, and its shards agree on everything but id.
TEST(ServerConfig, ShardKeysAreCheckedAndTheShippedExampleValidates) {
  const auto refusal = [](const std::string& ids, const std::string& id, const std::string& authority) {
    ServerConfig c;
    set_server_value(c, "shards.ids", ids);
    set_server_value(c, "server.id", id);
    set_server_value(c, "shards.model_authority", authority);
    try {
      c.validate();
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string("valid");
  };
  EXPECT_EQ(refusal("", "dnmap-server", ""), "valid");
  EXPECT_EQ(refusal("a,b", "b", ""), "valid");
  EXPECT_EQ(refusal("a,b", "b", "b"), "valid");
  EXPECT_NE(refusal("a,b", "c", "").find("shards.ids/server.id"), std::string::npos);
  EXPECT_NE(refusal("a,,b", "a", "").find("config key shards.ids: a shard map lists an empty shard id"),
            std::string::npos);
  EXPECT_NE(refusal("a,b,a", "a", "").find("'a' twice"), std::string::npos);
  EXPECT_NE(refusal("a,b", "a", "c").find("shards.model_authority"), std::string::npos);
  ServerConfig c;
  set_server_value(c, "shards.ids", " b , a ");
  set_server_value(c, "server.id", "b");
  EXPECT_EQ(c.shard_map().to_string(), "a,b");
  EXPECT_EQ(c.model_authority_id(), "a");
  ServerConfig single;
  EXPECT_FALSE(single.shard_map().sharded());
  EXPECT_EQ(single.model_authority_id(), single.id);

  std::vector<ServerConfig> shipped;
  for (const char* name : {"shard-0.yaml", "shard-1.yaml"}) {
    shipped.push_back(load_server_config(std::string(DNMAP_SOURCE_DIR) + "/deploy/shards/" + name));
    shipped.back().validate();
  }
  EXPECT_EQ(shipped[0].id, "shard-0");
  EXPECT_EQ(shipped[1].id, "shard-1");
  EXPECT_EQ(shipped[0].shard_map().shards(), shipped[1].shard_map().shards());
  EXPECT_EQ(shipped[0].model_authority_id(), "shard-0");
  EXPECT_EQ(shipped[1].model_authority_id(), "shard-0");
  shipped[1].id = shipped[0].id;
  shipped[1].store = shipped[0].store;
  EXPECT_EQ(to_yaml(shipped[0]), to_yaml(shipped[1])) << "the shards differ in more than their id and store";
}

}  // namespace
}  // namespace dnmap::server
