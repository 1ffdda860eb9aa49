// Throughput of the transport over the loopback profiles, writer and reader in two processes
// (or one, with --same-process): `dnmap_wire_bench --pair fast-cyclone --size 4MB --count 50`.
// --message submap streams submaps (points of --size bytes) instead of tiles; --secure PKI runs both
// participants with DDS-Security on the protocol's own topics (tiles: the server's identity writes, client_0
// reads; submaps: robot_0 writes in its partition, the server reads robot/*). Prints one JSON object.
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <optional>
#include <thread>

#include "dnmap/cli/cli_app.hpp"
#include "dnmap/parse.hpp"
#include "dnmap/transport/transport.hpp"

using namespace dnmap;
using namespace std::chrono_literals;

namespace {

size_t parse_size(const std::string& text) {
  size_t mult = 1;
  std::string digits = text;
  const auto ends = [&](const std::string& suffix) {
    return digits.size() > suffix.size() &&
           digits.compare(digits.size() - suffix.size(), suffix.size(), suffix) == 0;
  };
  if (ends("MB")) {
    mult = 1u << 20;
  } else if (ends("KB")) {
    mult = 1u << 10;
  }
  if (mult != 1) digits.resize(digits.size() - 2);
  const long long n = parse_int(digits, "--size");
  if (n <= 0 || n > 256ll * 1024 * 1024 / static_cast<long long>(mult))
    throw Error("--size must be in (0, 256MB]");
  return static_cast<size_t>(n) * mult;
}

transport::Vendor side(const std::string& name) {
  if (name == "fast") return transport::Vendor::fastdds;
  if (name == "cyclone") return transport::Vendor::cyclonedds;
  throw Error("--pair sides must be fast or cyclone, not '" + name + "'");
}

int64_t now_ns() {
  // steady_clock is CLOCK_MONOTONIC on Linux: comparable between the two processes.
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

uint8_t pattern(size_t i) {
  return static_cast<uint8_t>((i * 2654435761u) >> 24);
}

struct ReaderResult {
  int64_t received = 0;
  int64_t last_receipt_ns = 0;
  int64_t corrupt = 0;
};

// What is streamed: tiles (payload bytes) or submaps (x y z floats); the number is the sample's order.
template <class T>
struct Stream;
template <>
struct Stream<msg::TileUpdate> {
  static msg::TileUpdate make(size_t size) {
    msg::TileUpdate t;
    t.payload.resize(size);
    for (size_t i = 0; i < size; ++i) t.payload[i] = pattern(i);
    return t;
  }
  static void number(msg::TileUpdate& t, uint64_t n) { t.tile_version = n; }
  static uint64_t number(const msg::TileUpdate& t) { return t.tile_version; }
  static bool intact(const msg::TileUpdate& t, size_t size) {
    return t.payload.size() == size && t.payload[size / 2] == pattern(size / 2) &&
           t.payload[size - 1] == pattern(size - 1);
  }
};
template <>
struct Stream<Submap> {
  static Submap make(size_t size) {
    Submap s;
    s.robot_id = "robot_0";
    s.frame_id = "lidar";
    s.points.resize(std::max<size_t>(1, size / sizeof(Vec3f)));
    for (size_t i = 0; i < s.points.size(); ++i) s.points[i] = Vec3f(pattern(i), pattern(i + 1), 1.0f);
    return s;
  }
  static void number(Submap& s, uint64_t n) { s.sequence = n; }
  static uint64_t number(const Submap& s) { return s.sequence; }
  static bool intact(const Submap& s, size_t size) {
    const size_t n = std::max<size_t>(1, size / sizeof(Vec3f));
    return s.points.size() == n && s.points[n / 2].x() == pattern(n / 2) && s.points[n - 1].y() == pattern(n);
  }
};

// A stream: reliable keep-all with a bounded window, so a fast writer blocks instead of
// overwriting; one key, so samples stay in order.
transport::TopicQos stream_qos(int32_t window) {
  transport::TopicQos qos;
  qos.durability = transport::Durability::volatile_;
  qos.keep_all = true;
  qos.max_instances = 1;
  qos.max_samples = 2 * window;
  qos.max_blocking = 30s;
  qos.heartbeat = std::chrono::milliseconds(5);
  return qos;
}

template <class T>
ReaderResult run_reader(transport::Reader<T>& reader, int64_t count, size_t size) {
  ReaderResult r;
  const auto deadline = std::chrono::steady_clock::now() + 120s;
  while (r.received < count && std::chrono::steady_clock::now() < deadline) {
    if (auto t = reader.take(200ms)) {
      if (Stream<T>::number(*t) == 0) continue;  // the warm-up sample
      if (!Stream<T>::intact(*t, size)) ++r.corrupt;
      r.last_receipt_ns = now_ns();
      ++r.received;
    }
  }
  return r;
}

struct Setup {
  transport::Vendor wv, rv;
  int domain;
  std::string profiles, topic;
  std::optional<std::string> pki;  // --secure
  std::string writer_identity, reader_identity;
  std::vector<std::string> writer_partitions, reader_partitions;
};

transport::ParticipantConfig participant_config(const Setup& s, transport::Vendor v,
                                                const std::string& identity) {
  auto pc = transport::loopback_config(v, s.domain, s.profiles);
  if (s.pki) pc.security = transport::security_files(*s.pki, identity);
  return pc;
}

struct BenchOptions {
  std::string pair = "fast-cyclone", size = "4MB", message = "tile";
  long long count = 50, window = 0;  // window 0: the default below
  std::optional<int> domain;
  std::string profile_dir;
  std::optional<std::string> secure;
  bool same_process = false;
};

template <class T>
int bench(const BenchOptions& args, const Setup& setup, const std::string& pair) {
  const size_t size = parse_size(args.size);
  const int64_t count = args.count;
  // About 64 MB in flight by default, at most 64 samples: bounded memory for any sample size.
  const auto default_window = static_cast<long long>(std::clamp<size_t>((64u << 20) / size, 2, 64));
  const int64_t window = args.window > 0 ? args.window : default_window;
  const auto wv = setup.wv, rv = setup.rv;
  const std::string& topic = setup.topic;
  auto qos = stream_qos(static_cast<int32_t>(window));
  qos.partitions = setup.writer_partitions;
  // The reader holds more than the writer: its history never refuses a sample.
  auto reader_qos = stream_qos(static_cast<int32_t>(8 * window));
  reader_qos.partitions = setup.reader_partitions;
  const bool same_process = args.same_process;
  const auto make_reader_participant = [&] {
    return transport::Participant::create(participant_config(setup, rv, setup.reader_identity));
  };

  // The reader process is forked before any DDS entity exists in this one.
  int pipe_fd[2] = {-1, -1};
  pid_t child = -1;
  if (!same_process) {
    if (pipe(pipe_fd) != 0) throw Error("pipe failed");
    child = fork();
    if (child < 0) throw Error("fork failed");
    if (child == 0) {
      close(pipe_fd[0]);
      ReaderResult r;
      try {
        auto rp = make_reader_participant();
        auto reader = rp->template create_reader<T>(topic, reader_qos);
        r = run_reader(reader, count, size);
      } catch (const std::exception& e) {
        std::fprintf(stderr, "dnmap_wire_bench reader: %s\n", e.what());
      }
      const bool ok = write(pipe_fd[1], &r, sizeof r) == static_cast<ssize_t>(sizeof r);
      _exit(ok ? 0 : 1);
    }
    close(pipe_fd[1]);
  }

  auto wp = transport::Participant::create(participant_config(setup, wv, setup.writer_identity));
  std::unique_ptr<transport::Participant> rp;
  std::optional<transport::Reader<T>> reader;
  if (same_process) {
    rp = make_reader_participant();
    reader.emplace(rp->template create_reader<T>(topic, reader_qos));
  }
  auto writer = wp->template create_writer<T>(topic, qos);
  if (!writer.wait_matched(1, 15s)) throw Error("writer and reader did not match within 15 s");

  T tile = Stream<T>::make(size);
  Stream<T>::number(tile, 0);
  // Untimed warm-up sample (number 0), acknowledged before the clock starts.
  writer.write(tile);
  const bool warm_acked = writer.wait_for_acknowledgments(10s);

  ReaderResult result;
  std::thread consumer;
  if (same_process) consumer = std::thread([&] { result = run_reader(*reader, count, size); });
  const int64_t start = now_ns();
  // Paced by acknowledgements every `window` samples, in a history of twice that: a Fast DDS
  // keep-all writer whose history fills up stalled until max_blocking with small samples (measured).
  // Cyclone writers block correctly on a full history and are not paced.
  const bool pace = wv == transport::Vendor::fastdds;
  bool paced_ok = true;
  try {
    for (int64_t i = 1; i <= count && paced_ok; ++i) {
      Stream<T>::number(tile, static_cast<uint64_t>(i));
      writer.write(tile);
      if (pace && i % window == 0) paced_ok = writer.wait_for_acknowledgments(30s);
    }
  } catch (...) {
    if (consumer.joinable()) consumer.join();
    throw;
  }
  if (!paced_ok) std::fprintf(stderr, "dnmap_wire_bench: acknowledgements stalled\n");
  if (same_process) {
    consumer.join();
  } else {
    const bool got = read(pipe_fd[0], &result, sizeof result) == static_cast<ssize_t>(sizeof result);
    close(pipe_fd[0]);
    int status = 0;
    waitpid(child, &status, 0);
    if (!got) throw Error("reader process reported nothing");
  }
  const double seconds =
      static_cast<double>((result.received > 0 ? result.last_receipt_ns : now_ns()) - start) / 1e9;
  const double rate = static_cast<double>(result.received) / seconds;
  std::printf(
      "{\"pair\": \"%s\", \"message\": \"%s\", \"secure\": %s, \"processes\": %d, \"size_bytes\": %zu, "
      "\"count\": %lld, \"window\": %lld, "
      "\"received\": %lld, \"corrupt\": %lld, \"warmup_acked\": %s, \"seconds\": %.4f, \"samples_per_s\": "
      "%.1f, "
      "\"MB_per_s\": %.1f}\n",
      pair.c_str(), args.message.c_str(), setup.pki ? "true" : "false", same_process ? 1 : 2, size,
      static_cast<long long>(count), static_cast<long long>(window), static_cast<long long>(result.received),
      static_cast<long long>(result.corrupt), warm_acked ? "true" : "false", seconds, rate,
      rate * static_cast<double>(size) / (1 << 20));
  return result.received == count && result.corrupt == 0 ? 0 : 1;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Throughput of one writer and one reader over the loopback profiles (one JSON line)."};
  dnmap::cli::setup_app(app, "dnmap_wire_bench");
  BenchOptions o;
  app.add_option("--pair", o.pair, "writer-reader vendors")
      ->check(CLI::IsMember({"fast-cyclone", "fast-fast", "cyclone-fast", "cyclone-cyclone"}));
  app.add_option("--size", o.size, "sample size (e.g. 4MB, 64KB)");
  app.add_option("--count", o.count, "samples")->check(CLI::Range(1LL, 100000000LL));
  app.add_option("--window", o.window, "samples in flight (default clamp(64MB / size, 2, 64))")
      ->check(CLI::Range(1LL, 4096LL));
  app.add_option("--message", o.message, "sample type")->check(CLI::IsMember({"tile", "submap"}));
  app.add_option(
         "--secure", o.secure,
         "DDS-Security with a folder of deploy/security/dnmap-pki.sh (identities server, robot_0, client_0)")
      ->type_name("PKI_DIR")
      ->check(CLI::ExistingDirectory);
  app.add_flag("--same-process", o.same_process, "writer and reader in one process");
  app.add_option("--domain", o.domain, "DDS domain (default 10 + pid % 200)")->check(CLI::Range(0, 232));
  app.add_option("--profile-dir", o.profile_dir,
                 "folder of the loopback profiles (default: the installed ones)")
      ->check(CLI::ExistingDirectory);
  return dnmap::cli::run_app(app, argc, argv, [&] {
    const std::string& pair = o.pair;
    const auto dash = pair.find('-');
    Setup setup;
    setup.wv = side(pair.substr(0, dash));
    setup.rv = side(pair.substr(dash + 1));
    setup.domain = o.domain.value_or(10 + getpid() % 200);
    setup.profiles = o.profile_dir.empty() ? transport::default_profile_dir() : o.profile_dir;
    setup.pki = o.secure;
    const bool submaps = o.message == "submap";
    if (setup.pki) {
      // The protocol's own topics: the only ones the permissions grant.
      setup.topic = submaps ? transport::kSubmapTopic : transport::kTileTopic;
      setup.writer_identity = submaps ? "robot_0" : "server";
      setup.reader_identity = submaps ? "server" : "client_0";
      if (submaps) {
        setup.writer_partitions = {std::string(transport::kRobotPartitionPrefix) + "robot_0"};
        setup.reader_partitions = {std::string(transport::kRobotPartitionPrefix) + "*"};
      }
    } else {
      setup.topic = std::string(submaps ? "dnmap/bench_submaps_" : "dnmap/bench_") + std::to_string(getpid());
    }
    return submaps ? bench<Submap>(o, setup, pair) : bench<msg::TileUpdate>(o, setup, pair);
  });
}
