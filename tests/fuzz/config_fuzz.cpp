// libFuzzer: the YAML configuration parsers (dnmap's pipeline config, `dnmap map --config`, dnmap-server's,
// `--config`, and the DDS set-up's keys that dnmap-client and dnmap-viewer read) on the same bytes. The
// three share one reader of the bytes (config_text::read_yaml_entries, which their apply_yaml runs first):
// it reads them once, and each table applies the entries. Bad input must be refused with a dnmap::Error
// (anything else escapes and is a crash); an accepted config must print (to_yaml) to a text that parses
// back (apply_yaml, the whole path) to the same config, printed identically.
#include <cstdlib>
#include <string>
#include <vector>

#include "dnmap/config.hpp"
#include "dnmap/server/server_config.hpp"
#include "dnmap/transport/dds_config.hpp"

namespace {

using Entries = std::vector<dnmap::config_text::YamlEntry>;

// `validate` checks a config the entries were applied to (and throws dnmap::Error), `print` is to_yaml.
template <class C, class Validate, class Print>
void check(const dnmap::ConfigTable<C>& table, const Entries& entries, Validate validate, Print print) {
  C c;
  try {
    table.apply_entries(c, entries, "fuzz.yaml");
    validate(c);
  } catch (const dnmap::Error&) {
    return;
  }
  const std::string printed = print(c);
  C again;
  table.apply_yaml(again, printed, "printed.yaml");  // must not throw
  if (print(again) != printed) std::abort();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  Entries entries;
  try {
    entries = dnmap::config_text::read_yaml_entries(std::string(reinterpret_cast<const char*>(data), size), "fuzz.yaml");
  } catch (const dnmap::Error&) {
    return 0;
  }
  check(dnmap::pipeline_config_table(), entries, [](const dnmap::PipelineConfig& c) { c.validate(); },
        [](const dnmap::PipelineConfig& c) { return dnmap::to_yaml(c); });
  check(dnmap::server::server_config_table(), entries, [](const dnmap::server::ServerConfig& c) { c.validate(); },
        [](const dnmap::server::ServerConfig& c) { return dnmap::server::to_yaml(c); });
  const auto& dds = dnmap::transport::dds_config_table();
  check(dds, entries, [](const dnmap::transport::DdsOptions&) {},
        [&](const dnmap::transport::DdsOptions& o) { return dds.to_yaml(o); });
  return 0;
}
