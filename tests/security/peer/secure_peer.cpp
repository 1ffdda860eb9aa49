// One participant of the security tests, as its own process: a robot, a reader or a forger, with or
// without DDS-Security credentials. Prints one JSON line of what it saw; the test judges it.
//   dnmap_secure_peer MODE --vendor V --domain D [--pki DIR --identity NAME [--no-access-control]
//                     [--no-crl] [--permissions FILE]] [options]
//   submit --robot-id ID [--claim ID2] [--first N] [--count K] [--seconds S]
//       K submaps (a street corner as a lidar sees it) with sequence numbers N..N+K-1, as robot ID through
//       the SubmapSender; with --claim, written raw in ID's partition but naming robot ID2. Counts the acks
//       for the submaps' robot id and sequence numbers.
//   read [--seconds S] [--no-acks]   counts the model, tile, delta, status and ack samples that arrive, and
//       apart from them the forged ones (with the marks `forge` puts on its samples)
//   forge --what tile|ack|model [--seconds S] [--ack-robot ID]
//       publishes a forged sample every 100 ms on the default partition (a tile of region (999, 999), an
//       ACCEPTED ack of sequence number 4242, or model version 999)
#include <chrono>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <set>
#include <thread>

#include <CLI/CLI.hpp>
#include <optional>
#include "dnmap/transport/submap_link.hpp"
#include "dnmap/transport/transport.hpp"

namespace {

using namespace dnmap;
using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;

std::string json_escape(const std::string& s) {
  std::string o;
  for (char c : s) {
    if (c == '"' || c == '\\') o += '\\';
    if (static_cast<unsigned char>(c) < 0x20) continue;
    o += c;
  }
  return o;
}

// A robot at (x0, 0) beside a wall: the ground and the wall face within 15 m, as a scan would sample them.
Submap street_submap(uint64_t seq) {
  Submap s;
  s.sequence = seq;
  s.stamp = std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
  s.frame_id = "lidar";
  s.position = Vec3d(static_cast<double>(seq % 8), 0.0, 1.7);
  s.orientation = Eigen::Quaterniond::Identity();
  for (float x = -12.0f; x <= 12.0f; x += 0.15f)
    for (float y = -6.0f; y <= 6.0f; y += 0.15f) s.points.emplace_back(x, y, -1.7f);  // ground
  for (float x = -12.0f; x <= 12.0f; x += 0.15f)
    for (float z = -1.7f; z <= 2.5f; z += 0.15f) s.points.emplace_back(x, 6.0f, z);  // wall
  return s;
}

struct PeerOptions {
  std::string vendor, profile_dir = DNMAP_DDS_PROFILE_DIR, identity, robot_id, what, ack_robot = "robot_0";
  std::optional<std::string> pki, permissions, claim;
  int domain = 0, count = 1;
  long long first = 0;
  double seconds = 5.0;
  bool no_access_control = false, no_acks = false, no_crl = false;
};

int run(const std::string& mode, const PeerOptions& args) {
  transport::ParticipantConfig pc =
      transport::loopback_config(transport::parse_vendor(args.vendor), args.domain, args.profile_dir);
  if (const auto& pki = args.pki) {
    auto files = transport::security_files(*pki, args.identity);
    if (args.no_access_control) files.access_control = false;
    if (args.no_crl) files.crl.clear();  // a revoked participant does not load the list naming it
    if (const auto& p = args.permissions) files.permissions = *p;  // e.g. another identity's signed grant
    pc.security = files;
  }
  const double seconds = args.seconds;
  std::unique_ptr<transport::Participant> p;
  try {
    p = transport::Participant::create(pc);
  } catch (const Error& e) {
    std::printf("{\"participant\": false, \"error\": \"%s\"}\n", json_escape(e.what()).c_str());
    return 3;
  }

  if (mode == "submit") {
    const std::string robot = args.robot_id;
    const std::string claim = args.claim.value_or(robot);
    const uint64_t first = static_cast<uint64_t>(args.first);
    const int count = args.count;
    std::set<uint64_t> seqs;
    for (int i = 0; i < count; ++i) seqs.insert(first + static_cast<uint64_t>(i));
    int accepted = 0, duplicate = 0, rejected = 0, matched = 0;
    std::string error;
    try {
      auto acks = p->create_reader<msg::SubmapAck>(transport::kSubmapAckTopic, transport::ack_qos());
      std::optional<transport::SubmapSender> sender;
      std::optional<transport::Writer<Submap>> raw;
      if (claim == robot) {
        sender.emplace(*p, robot, transport::SubmapSenderConfig{std::chrono::milliseconds(700), 64});
      } else {
        transport::TopicQos q = transport::submap_qos();
        if (p->secure()) q.partitions = {transport::kRobotPartitionPrefix + robot};
        raw.emplace(p->create_writer<Submap>(transport::kSubmapTopic, q));
      }
      const auto start = Clock::now();
      auto last_raw = start - 1h;
      bool sent = false;
      std::set<uint64_t> answered;
      while (Clock::now() - start < std::chrono::duration<double>(seconds) && answered.size() < seqs.size()) {
        if (sender && !sent) {
          sender->set_next_sequence(first);
          for (int i = 0; i < count; ++i) sender->submit(street_submap(first + static_cast<uint64_t>(i)));
          sent = true;
        }
        if (sender) sender->poll();
        // The forger re-sends like a robot would, so a late match still sees every submap.
        if (raw && Clock::now() - last_raw > 700ms) {
          for (const uint64_t seq : seqs) {
            Submap s = street_submap(seq);
            s.robot_id = claim;
            s.frame_id = "forged";  // so a store holding it shows whose copy it kept
            raw->write(s);
          }
          last_raw = Clock::now();
        }
        while (auto a = acks.take()) {
          if (a->robot_id != claim || !seqs.count(a->seq) || !answered.insert(a->seq).second) continue;
          if (a->status == msg::AckStatus::accepted) ++accepted;
          if (a->status == msg::AckStatus::duplicate) ++duplicate;
          if (a->status == msg::AckStatus::rejected) ++rejected;
        }
        matched = std::max(matched, acks.match_status().current_count);
        acks.wait_for_data(20ms);
      }
    } catch (const Error& e) {
      error = e.what();
    }
    std::printf(
        "{\"participant\": true, \"accepted\": %d, \"duplicate\": %d, \"rejected\": %d, \"ack_writers\": %d, "
        "\"error\": \"%s\"}\n",
        accepted, duplicate, rejected, matched, json_escape(error).c_str());
    return 0;
  }

  if (mode == "read") {
    int models = 0, tiles = 0, deltas = 0, statuses = 0, acks = 0;
    int forged = 0;  // samples with the forger's marks: region (999, 999), model version 999, ack seq 4242
    std::set<std::string> robots;  // every robot the server's status counted an accepted submap for
    std::string error;
    try {
      auto m = p->create_reader<msg::GlobalModel>(transport::kModelTopic, transport::map_qos());
      auto t = p->create_reader<msg::TileUpdate>(transport::kTileTopic, transport::map_qos());
      auto d = p->create_reader<msg::TileUpdate>(transport::kTileDeltaTopic, transport::delta_qos());
      auto s = p->create_reader<msg::ServerStatus>(transport::kStatusTopic, transport::status_qos());
      std::optional<transport::Reader<msg::SubmapAck>> a;
      if (!args.no_acks)
        a.emplace(p->create_reader<msg::SubmapAck>(transport::kSubmapAckTopic, transport::ack_qos()));
      const auto start = Clock::now();
      while (Clock::now() - start < std::chrono::duration<double>(seconds)) {
        // Forged samples are counted apart from the genuine ones.
        while (auto x = m.take()) ++(x->version == 999 ? forged : models);
        while (auto x = t.take()) ++(x->region_x == 999 ? forged : tiles);
        while (auto x = d.take()) ++(x->region_x == 999 ? forged : deltas);
        while (auto st = s.take()) {
          ++statuses;
          for (const auto& r : st->robots)
            if (r.submaps_accepted > 0) robots.insert(r.robot_id);
        }
        if (a)
          while (auto x = a->take()) ++(x->seq == 4242 ? forged : acks);
        std::this_thread::sleep_for(50ms);
      }
    } catch (const Error& e) {
      error = e.what();
    }
    std::string list;
    for (const auto& r : robots) list += (list.empty() ? "\"" : ", \"") + json_escape(r) + "\"";
    std::printf(
        "{\"participant\": true, \"models\": %d, \"tiles\": %d, \"deltas\": %d, \"statuses\": %d, \"acks\": "
        "%d, "
        "\"forged\": %d, \"robots_accepted\": [%s], \"error\": \"%s\"}\n",
        models, tiles, deltas, statuses, acks, forged, list.c_str(), json_escape(error).c_str());
    return 0;
  }

  if (mode == "forge") {
    const std::string what = args.what;
    int written = 0, matched = 0;
    std::string error;
    try {
      const auto start = Clock::now();
      const auto until = [&] { return Clock::now() - start < std::chrono::duration<double>(seconds); };
      if (what == "tile") {
        auto w = p->create_writer<msg::TileUpdate>(transport::kTileTopic, transport::map_qos());
        for (uint64_t v = 1; until(); ++v, ++written, std::this_thread::sleep_for(100ms)) {
          w.write(msg::TileUpdate{999, 999, v, 1, msg::TileOp::update, std::vector<uint8_t>(64, 0xAB)});
          matched = std::max(matched, w.match_status().current_count);
        }
      } else if (what == "ack") {
        auto w = p->create_writer<msg::SubmapAck>(transport::kSubmapAckTopic, transport::ack_qos());
        const std::string robot = args.ack_robot;
        const uint64_t seq = 4242;
        for (; until(); ++written, std::this_thread::sleep_for(100ms)) {
          w.write(msg::SubmapAck{robot, seq, msg::AckStatus::accepted, "", "", ""});
          matched = std::max(matched, w.match_status().current_count);
        }
      } else if (what == "model") {
        auto w = p->create_writer<msg::GlobalModel>(transport::kModelTopic, transport::map_qos());
        for (; until(); ++written, std::this_thread::sleep_for(100ms)) {
          w.write(msg::GlobalModel{"forger", 999, std::vector<uint8_t>(64, 0xCD)});
          matched = std::max(matched, w.match_status().current_count);
        }
      } else {
        throw Error("--what takes tile, ack or model");
      }
    } catch (const Error& e) {
      error = e.what();
    }
    std::printf("{\"participant\": true, \"written\": %d, \"readers_matched\": %d, \"error\": \"%s\"}\n",
                written, matched, json_escape(error).c_str());
    return 0;
  }
  throw Error("unknown mode '" + mode + "' (submit, read, forge)");
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"A participant of the security tests: submit submaps, read a topic, or forge samples."};
  PeerOptions o;
  std::string mode;
  app.add_option("mode", mode, "what to do")->required()->check(CLI::IsMember({"submit", "read", "forge"}));
  app.add_option("--vendor", o.vendor)->required();
  app.add_option("--domain", o.domain)->check(CLI::Range(0, 232));
  app.add_option("--profile-dir", o.profile_dir);
  app.add_option("--pki", o.pki);
  app.add_option("--identity", o.identity);
  app.add_option("--permissions", o.permissions);
  app.add_option("--robot-id", o.robot_id);
  app.add_option("--claim", o.claim);
  app.add_option("--first", o.first);
  app.add_option("--count", o.count);
  app.add_option("--seconds", o.seconds);
  app.add_option("--what", o.what);
  app.add_option("--ack-robot", o.ack_robot);
  app.add_flag("--no-access-control", o.no_access_control);
  app.add_flag("--no-acks", o.no_acks);
  app.add_flag("--no-crl", o.no_crl);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }
  try {
    return run(mode, o);
  } catch (const std::exception& e) {
    std::cerr << "dnmap_secure_peer: " << e.what() << "\n";
    return 2;
  }
}
