#include "dnmap/transport/transport.hpp"

#include <filesystem>
#include <fstream>

#include "backends.hpp"
#include "dnmap/transport/fault_injection.hpp"
#include "dnmap/types.hpp"

namespace dnmap::transport {

SecurityFiles security_files(const std::string& pki_dir, const std::string& identity) {
  namespace fs = std::filesystem;
  if (identity.empty() || identity.find('/') != std::string::npos || identity == "." || identity == "..")
    throw Error("security: identity name '" + identity + "' is not a folder name of " + pki_dir);
  std::error_code ec;
  const fs::path dir = fs::absolute(pki_dir, ec);
  if (ec || !fs::is_directory(dir))
    throw Error("security: PKI folder " + pki_dir + " does not exist (make one with deploy/security/dnmap-pki.sh)");
  const auto need = [&](const fs::path& file, const std::string& what) {
    if (!fs::is_regular_file(file) || !std::ifstream(file))
      throw Error("security: " + what + " " + file.string() + " is missing or unreadable" +
                  (file.parent_path() != dir ? " (is " + identity + " enrolled? deploy/security/dnmap-pki.sh enrol)"
                                             : ""));
    return file.string();
  };
  SecurityFiles f;
  f.identity_ca = need(dir / "identity_ca.pem", "identity CA");
  f.permissions_ca = need(dir / "permissions_ca.pem", "permissions CA");
  f.governance = need(dir / "governance.p7s", "signed governance");
  f.identity_certificate = need(dir / identity / "cert.pem", "identity certificate");
  f.private_key = need(dir / identity / "key.pem", "identity private key");
  f.permissions = need(dir / identity / "permissions.p7s", "identity's signed permissions");
  if (fs::exists(dir / "crl.pem")) f.crl = need(dir / "crl.pem", "revocation list");
  return f;
}

Vendor parse_vendor(std::string_view name) {
  if (name == "fastdds" || name == "fast") return Vendor::fastdds;
  if (name == "cyclonedds" || name == "cyclone") return Vendor::cyclonedds;
  std::string enabled;
  for (const Vendor v : available_vendors())
    enabled += std::string(enabled.empty() ? "" : ", ") + vendor_name(v);
  throw Error("transport vendor '" + std::string(name) + "' is not one of: " + enabled);
}

const char* vendor_name(Vendor vendor) {
  return vendor == Vendor::fastdds ? "fastdds" : "cyclonedds";
}

std::vector<Vendor> available_vendors() {
  std::vector<Vendor> v;
#ifdef DNMAP_WITH_FASTDDS
  v.push_back(Vendor::fastdds);
#endif
#ifdef DNMAP_WITH_CYCLONEDDS
  v.push_back(Vendor::cyclonedds);
#endif
  return v;
}

std::unique_ptr<Participant> Participant::create(const ParticipantConfig& config) {
  switch (config.vendor) {
    case Vendor::fastdds:
#ifdef DNMAP_WITH_FASTDDS
      return make_fastdds_participant(config);
#else
      throw Error("transport vendor fastdds is not built (DNMAP_WITH_FASTDDS=OFF)");
#endif
    case Vendor::cyclonedds:
#ifdef DNMAP_WITH_CYCLONEDDS
      return make_cyclone_participant(config);
#else
      throw Error("transport vendor cyclonedds is not built (DNMAP_WITH_CYCLONEDDS=OFF)");
#endif
  }
  throw Error("transport: unknown vendor");
}

#ifndef DNMAP_WITH_FASTDDS
InjectedLoss fastdds_injected_loss() {
  return {};
}
#endif

}  // namespace dnmap::transport
