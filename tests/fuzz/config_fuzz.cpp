// libFuzzer: the YAML configuration parsers (dnmap's pipeline config, `dnmap map --config`, dnmap-server's,
// `--config`, and the DDS set-up's keys that dnmap-client and dnmap-viewer read) on the same bytes. Bad input must be refused with a dnmap::Error (anything
// else escapes and is a crash); an accepted config must print (to_yaml) to a text that parses back to the
// same config, printed identically.
#include <cstdlib>
#include <string>

#include "dnmap/config.hpp"
#include "dnmap/server/server_config.hpp"
#include "dnmap/transport/dds_config.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  {
    dnmap::PipelineConfig c;
    bool ok = true;
    try {
      dnmap::apply_yaml(c, text, "fuzz.yaml");
      c.validate();
    } catch (const dnmap::Error&) {
      ok = false;
    }
    if (ok) {
      const std::string printed = dnmap::to_yaml(c);
      dnmap::PipelineConfig again;
      dnmap::apply_yaml(again, printed, "printed.yaml");  // must not throw
      if (dnmap::to_yaml(again) != printed) std::abort();
    }
  }
  {
    dnmap::server::ServerConfig c;
    bool ok = true;
    try {
      dnmap::server::apply_server_yaml(c, text, "fuzz.yaml");
      c.validate();
    } catch (const dnmap::Error&) {
      ok = false;
    }
    if (ok) {
      const std::string printed = dnmap::server::to_yaml(c);
      dnmap::server::ServerConfig again;
      dnmap::server::apply_server_yaml(again, printed, "printed.yaml");
      if (dnmap::server::to_yaml(again) != printed) std::abort();
    }
  }
  {
    const auto& table = dnmap::transport::dds_config_table();
    dnmap::transport::DdsOptions o;
    bool ok = true;
    try {
      table.apply_yaml(o, text, "fuzz.yaml");
    } catch (const dnmap::Error&) {
      ok = false;
    }
    if (ok) {
      const std::string printed = table.to_yaml(o);
      dnmap::transport::DdsOptions again;
      table.apply_yaml(again, printed, "printed.yaml");
      if (table.to_yaml(again) != printed) std::abort();
    }
  }
  return 0;
}
