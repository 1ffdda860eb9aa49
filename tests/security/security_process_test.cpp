// DDS-Security with real processes (docs/security.md): a PKI made at test time by
// deploy/security/dnmap-pki.sh, a secured dnmap-server, and participants of their own (dnmap_secure_peer)
// that play the fleet and its attackers over the loopback profiles, on a domain of this test's own:
// - a participant without a certificate neither writes submaps nor reads the model or tiles, nor forges them;
// - robot A cannot write as robot B: not in B's partition (its permissions refuse it), not with B's signed
//   permissions, and not by naming B in a submap in its own partition (the server refuses it without an ack,
//   so B's own submap of that sequence number is still accepted, not a "duplicate");
// - a client cannot publish tiles, the model or acks;
// - a revoked robot (its certificate in the CRL) is refused even when it does not load the CRL itself.
// Each server vendor with peers of the same vendor, and the cross-vendor pairing that interoperates.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <future>
#include <map>
#include <regex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "../test_domain.hpp"
#include "dnmap/server/store.hpp"

namespace {

using namespace std::chrono_literals;
namespace fs = std::filesystem;

const fs::path kBin = DNMAP_BINARY_DIR;
const fs::path kSource = DNMAP_SOURCE_DIR;

// This process's own domain for `salt` (../test_domain.hpp).
int domain_for(int salt) {
  return dnmap::dds_test::reserve_domain(salt);
}

std::string run(const std::string& cmd) {
  std::string out;
  if (FILE* f = ::popen(cmd.c_str(), "r")) {
    char buf[4096];
    size_t n;
    while ((n = std::fread(buf, 1, sizeof(buf), f)) > 0) out.append(buf, n);
    ::pclose(f);
  }
  return out;
}

// One field of a peer's JSON line: a number (-1 when absent), or a string.
int num(const std::string& json, const std::string& key) {
  std::smatch m;
  if (std::regex_search(json, m, std::regex("\"" + key + "\": (-?[0-9]+)"))) return std::stoi(m[1]);
  return -1;
}
std::string str(const std::string& json, const std::string& key) {
  std::smatch m;
  if (std::regex_search(json, m, std::regex("\"" + key + "\": (\"[^\"]*\"|\\[[^\\]]*\\]|true|false)")))
    return m[1];
  return "";
}

class SecureFleet {
 public:
  explicit SecureFleet(const std::string& name)
      : dir_(fs::temp_directory_path() / ("dnmap_sec_" + name + "_" + std::to_string(getpid()))) {
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    pki_ = dir_ / "pki";
    const std::string script = (kSource / "deploy/security/dnmap-pki.sh").string();
    const std::string log = (dir_ / "pki.log").string();
    if (std::system(
            (script + " init " + pki_.string() + " --robots 3 --clients 1 > " + log + " 2>&1").c_str()) !=
            0 ||
        std::system((script + " revoke " + pki_.string() + " robot_2 >> " + log + " 2>&1").c_str()) != 0)
      throw std::runtime_error("dnmap-pki.sh failed: see " + log);
  }
  ~SecureFleet() {
    stop_server();
    fs::remove_all(dir_);
  }

  void start_server(const std::string& vendor, int domain) {
    server_ = ::fork();
    if (server_ == 0) {
      const std::string exe = (kBin / "server/dnmap-server").string();
      const std::string log = (dir_ / "server.log").string();
      if (!std::freopen(log.c_str(), "a", stderr)) ::_exit(126);
      std::vector<std::string> a = {exe,
                                    "--store",
                                    (dir_ / "map.db").string(),
                                    "--vendor",
                                    vendor,
                                    "--domain",
                                    std::to_string(domain),
                                    "--set",
                                    "security.enabled=true",
                                    "--set",
                                    "security.dir=" + pki_.string(),
                                    "--set",
                                    "update.iterations=20",
                                    "--set",
                                    "update.refine_iterations=0",
                                    "--set",
                                    "server.status_period=0.5"};
      std::vector<char*> argv;
      for (auto& s : a) argv.push_back(s.data());
      argv.push_back(nullptr);
      ::execv(exe.c_str(), argv.data());
      ::_exit(127);
    }
  }
  void stop_server() {
    if (server_ <= 0) return;
    ::kill(server_, SIGTERM);
    int status = 0;
    for (int i = 0; i < 200 && ::waitpid(server_, &status, WNOHANG) == 0; ++i)
      std::this_thread::sleep_for(50ms);
    if (::waitpid(server_, &status, WNOHANG) == 0) {
      ::kill(server_, SIGKILL);
      ::waitpid(server_, &status, 0);
    }
    server_ = -1;
  }
  bool server_alive() const { return server_ > 0 && ::waitpid(server_, nullptr, WNOHANG) == 0; }
  std::string server_log() const { return run("cat " + (dir_ / "server.log").string()); }

  // A peer process; `identity` empty: no security at all.
  std::future<std::string> peer(const std::string& mode, const std::string& vendor, int domain,
                                const std::string& identity, const std::string& options) const {
    std::string cmd = (kBin / "tests/dnmap_secure_peer").string() + " " + mode + " --vendor " + vendor +
                      " --domain " + std::to_string(domain);
    if (!identity.empty()) cmd += " --pki " + pki_.string() + " --identity " + identity;
    cmd += " " + options + " 2>/dev/null";
    return std::async(std::launch::async, [cmd] { return run(cmd); });
  }
  const fs::path& pki() const { return pki_; }
  fs::path store() const { return dir_ / "map.db"; }

 private:
  fs::path dir_, pki_;
  pid_t server_ = -1;
};

struct Vendors {
  std::string server, peers;
};
void PrintTo(const Vendors& v, std::ostream* os) {
  *os << "server " << v.server << ", peers " << v.peers;
}

class SecureServer : public ::testing::TestWithParam<Vendors> {};

TEST_P(SecureServer, OnlyEnrolledRobotsWriteAsThemselvesAndOnlyTheServerPublishes) {
  const auto [sv, pv] = GetParam();
  SecureFleet fleet(sv + "_" + pv);
  const int domain = domain_for(sv != pv ? 12 : sv == "fastdds" ? 0 : 6);
  fleet.start_server(sv, domain);

  // The fleet works: robot_0 is answered, and an enrolled client reads the model and the tiles.
  const std::string first =
      fleet.peer("submit", pv, domain, "robot_0", "--robot-id robot_0 --count 3 --seconds 20").get();
  ASSERT_EQ(num(first, "accepted"), 3) << first << "\n" << fleet.server_log();

  // The attackers, at once. Only the Fast DDS peer can skip its own access control (Cyclone loads its
  // plugins as a set), so a forging client is unsecured on Cyclone and then also refused at authentication.
  const bool fast = pv == "fastdds";
  auto no_cert_submit = fleet.peer("submit", pv, domain, "", "--robot-id robot_9 --count 1 --seconds 5");
  auto no_cert_read = fleet.peer("read", pv, domain, "", "--seconds 5");
  auto no_cert_forge = fleet.peer("forge", pv, domain, "", "--what tile --seconds 5");
  auto claim = fleet.peer("submit", pv, domain, "robot_1",
                          "--robot-id robot_1 --claim robot_0 --first 100 --seconds 5");
  auto other_partition =
      fleet.peer("submit", pv, domain, "robot_1", "--robot-id robot_0 --first 101 --seconds 3");
  auto stolen_grant = fleet.peer("submit", pv, domain, "robot_1",
                                 "--robot-id robot_0 --first 102 --seconds 4 --permissions " +
                                     (fleet.pki() / "robot_0/permissions.p7s").string());
  auto revoked = fleet.peer("submit", pv, domain, "robot_2", "--robot-id robot_2 --no-crl --seconds 5");
  auto client_tile = fleet.peer("forge", pv, domain, "client_0", "--what tile --seconds 4");
  auto client_ack = fleet.peer("forge", pv, domain, "client_0", "--what ack --seconds 4");
  auto client_model =
      fleet.peer("forge", pv, domain, "client_0",
                 std::string("--what model --seconds 4") + (fast ? " --no-access-control" : ""));
  auto rogue_ack = fleet.peer("forge", pv, domain, fast ? "client_0" : "",
                              std::string("--what ack --seconds 4") + (fast ? " --no-access-control" : ""));
  // Witnesses: an enrolled client and robot_0 read what arrives, forged samples included.
  auto client_read = fleet.peer("read", pv, domain, "client_0", "--no-acks --seconds 5");
  auto robot_read = fleet.peer("read", pv, domain, "robot_0", "--seconds 5");

  const std::string r_no_cert_submit = no_cert_submit.get(), r_no_cert_read = no_cert_read.get();
  // No answer at all (on Cyclone its ack reader does match the unsecured ack forger, whose acks name
  // robot_0).
  EXPECT_EQ(num(r_no_cert_submit, "accepted") + num(r_no_cert_submit, "duplicate") +
                num(r_no_cert_submit, "rejected"),
            0)
      << r_no_cert_submit;
  EXPECT_EQ(num(r_no_cert_read, "models"), 0) << r_no_cert_read;
  EXPECT_EQ(num(r_no_cert_read, "tiles"), 0) << r_no_cert_read;
  EXPECT_EQ(num(r_no_cert_read, "statuses"), 0) << r_no_cert_read;
  // (The unsecured peers do talk to each other: the forger's tiles reach the unsecured reader only.)
  const std::string r_no_cert_forge = no_cert_forge.get();
  EXPECT_GT(num(r_no_cert_forge, "written"), 0) << r_no_cert_forge;

  // robot_1 naming robot_0 in its own partition: refused by the server, and no ack (not even a rejection,
  // which would end robot_0's wait for its own seq 100).
  const std::string r_claim = claim.get();
  EXPECT_EQ(num(r_claim, "ack_writers"), 1) << r_claim;  // it is enrolled: it does see the server
  EXPECT_EQ(num(r_claim, "accepted") + num(r_claim, "duplicate") + num(r_claim, "rejected"), 0) << r_claim;
  // In robot_0's partition: its own access control refuses the writer.
  const std::string r_other = other_partition.get();
  EXPECT_EQ(num(r_other, "accepted"), 0) << r_other;
  EXPECT_NE(str(r_other, "error"), "\"\"") << r_other;
  // With robot_0's signed permissions: they name another subject, so no participant starts.
  const std::string r_stolen = stolen_grant.get();
  EXPECT_EQ(str(r_stolen, "participant"), "false") << r_stolen;
  // Revoked: the server's CRL refuses it at authentication, so it never sees an ack writer.
  const std::string r_revoked = revoked.get();
  EXPECT_EQ(num(r_revoked, "ack_writers"), 0) << r_revoked;
  EXPECT_EQ(num(r_revoked, "accepted"), 0) << r_revoked;
  // A client cannot create tile or ack writers; one that skips its own access control matches no reader.
  for (auto* f : {&client_tile, &client_ack}) {
    const std::string r = f->get();
    EXPECT_EQ(num(r, "written"), 0) << r;
    EXPECT_NE(str(r, "error"), "\"\"") << r;
  }
  const std::string r_model = client_model.get(), r_rogue = rogue_ack.get();
  EXPECT_EQ(num(r_model, "readers_matched"), 0) << r_model;
  if (fast) {
    EXPECT_EQ(num(r_rogue, "readers_matched"), 0) << r_rogue;  // authenticated, no permissions
  }

  const std::string r_client = client_read.get(), r_robot = robot_read.get();
  EXPECT_GE(num(r_client, "models"), 1) << r_client;
  EXPECT_GE(num(r_client, "tiles"), 1) << r_client;
  EXPECT_EQ(num(r_client, "forged"), 0) << r_client;
  EXPECT_EQ(num(r_robot, "forged"), 0) << r_robot;
  EXPECT_GE(num(r_robot, "acks"), 3) << r_robot;  // the server's acks of robot_0's first submaps
  // The server counted accepted submaps for robot_0 only.
  EXPECT_EQ(str(r_client, "robots_accepted"), "[\"robot_0\"]") << r_client;

  // robot_0's own seq 100 is new to the server: the forged copy was never stored.
  const std::string own =
      fleet.peer("submit", pv, domain, "robot_0", "--robot-id robot_0 --first 100 --seconds 10").get();
  EXPECT_EQ(num(own, "accepted"), 1) << own;
  EXPECT_EQ(num(own, "duplicate"), 0) << own;
  EXPECT_TRUE(fleet.server_alive());
  const std::string log = fleet.server_log();
  EXPECT_NE(log.find("refused a submap naming robot_0 seq 100: robot robot_1 wrote as robot robot_0"),
            std::string::npos)
      << log;
  // The store (read after the server stopped) holds robot_0's own copy of seq 100 and nothing of the
  // attackers: not robot_9's (no certificate), robot_1's forgery, robot_0 seq 101/102, or the revoked
  // robot_2.
  fleet.stop_server();
  const dnmap::server::Store store(fleet.store());
  const auto kept = store.get_submap("robot_0", 100);
  ASSERT_TRUE(kept.has_value());
  EXPECT_EQ(kept->frame_id, "lidar");  // the forger marks its copies "forged"
  EXPECT_FALSE(store.get_submap("robot_9", 0).has_value());
  EXPECT_FALSE(store.get_submap("robot_0", 101).has_value());
  EXPECT_FALSE(store.get_submap("robot_0", 102).has_value());
  EXPECT_FALSE(store.get_submap("robot_2", 0).has_value());
  EXPECT_EQ(store.submap_count(), 4u);  // robot_0's 0, 1, 2 and 100
}

// Same vendor on every side, for each vendor; and a Fast DDS server with a Cyclone DDS fleet. Secured, the
// vendors interoperate only where the Cyclone participant leads the PKI-DH handshake, i.e. has the lower
// GUID, which PKI-DH derives from the SHA-256 of the certificate subject (docs/security.md, "Vendors"): for
// the script's subjects that holds for robot_0, robot_1 and client_0 against the server (robot_2, revoked
// here, would fail the handshake anyway).
INSTANTIATE_TEST_SUITE_P(Vendors, SecureServer,
                         ::testing::Values(Vendors{"fastdds", "fastdds"}, Vendors{"cyclonedds", "cyclonedds"},
                                           Vendors{"fastdds", "cyclonedds"}),
                         [](const auto& p) { return p.param.server + "_" + p.param.peers; });

// The script's inventory: states from the CRL, and the handshake order keys that decide which secured
// Fast/Cyclone pairs work (the Cyclone side must have the lower key; the mixed test above relies on it).
TEST(SecureConfig, InventoryShowsRevocationAndHandshakeOrder) {
  SecureFleet fleet("show");
  const std::string out =
      run((kSource / "deploy/security/dnmap-pki.sh").string() + " show " + fleet.pki().string());
  std::map<std::string, std::pair<std::string, std::string>> id;  // name -> (state, key)
  std::istringstream lines(out);
  std::string name, role, state, key;
  while (lines >> name >> role >> state >> key) id[name] = {state, key};
  ASSERT_EQ(id.size(), 5u) << out;
  EXPECT_EQ(id["robot_2"].first, "revoked") << out;
  for (const char* n : {"server", "robot_0", "robot_1", "client_0"}) EXPECT_EQ(id[n].first, "valid") << out;
  for (const char* n : {"robot_0", "robot_1", "client_0"})
    EXPECT_LT(id[n].second, id["server"].second) << out;
}

// Misconfiguration is refused before anything joins the domain, naming what is missing.
TEST(SecureConfig, MissingFilesAreNamed) {
  SecureFleet fleet("config");
  fs::remove(fleet.pki() / "robot_1/key.pem");
  const std::string client = (kBin / "client/dnmap-client").string();
  const std::string server = (kBin / "server/dnmap-server").string();
  std::string out = run(client + " follow --duration 0 --security " + fleet.pki().string() +
                        " --identity robot_1 --domain 229 2>&1");
  EXPECT_NE(out.find("identity private key " + (fleet.pki() / "robot_1/key.pem").string() + " is missing"),
            std::string::npos)
      << out;
  out = run(client + " follow --duration 0 --security " + fleet.pki().string() + " --domain 229 2>&1");
  EXPECT_NE(out.find("--security needs --identity NAME"), std::string::npos) << out;
  out = run(server + " --set security.enabled=true --store /dev/null --domain 229 2>&1");
  EXPECT_NE(out.find("security.dir"), std::string::npos) << out;
  out = run(server + " --set security.enabled=true --set security.dir=" + fleet.pki().string() +
            " --set security.identity=robot_7 --store /dev/null --domain 229 2>&1");
  EXPECT_NE(out.find((fleet.pki() / "robot_7/cert.pem").string() + " is missing"), std::string::npos) << out;
  out = run(server + " --set security.enabled=sure --print-config 2>&1");
  EXPECT_NE(out.find("security.enabled: value 'sure' is out of range (allowed: true | false)"), std::string::npos) << out;
}

}  // namespace
