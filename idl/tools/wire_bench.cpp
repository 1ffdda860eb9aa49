// Throughput of the transport over the loopback profiles, writer and reader in two processes
// (or one, with --same-process): `dnmap_wire_bench --pair fast-cyclone --size 4MB --count 50`.
// Prints one JSON object.
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <optional>
#include <thread>

#include "dnmap/args.hpp"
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

ReaderResult run_reader(transport::Reader<msg::TileUpdate>& reader, int64_t count, size_t size) {
  ReaderResult r;
  const auto deadline = std::chrono::steady_clock::now() + 120s;
  while (r.received < count && std::chrono::steady_clock::now() < deadline) {
    if (auto t = reader.take(200ms)) {
      if (t->tile_version == 0) continue;  // the warm-up sample
      if (t->payload.size() != size || t->payload[size / 2] != pattern(size / 2) ||
          t->payload[size - 1] != pattern(size - 1)) {
        ++r.corrupt;
      }
      r.last_receipt_ns = now_ns();
      ++r.received;
    }
  }
  return r;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    const Args args(argc - 1, argv + 1, {"pair", "size", "count", "domain", "profile-dir", "window"},
                    {"help", "same-process"});
    if (args.flag("help")) {
      std::puts(
          "dnmap_wire_bench --pair fast-cyclone|fast-fast|cyclone-fast|cyclone-cyclone --size 4MB --count "
          "50\n"
          "  [--window clamp(64MB / size, 2, 64)] [--same-process] [--domain D] [--profile-dir deploy/dds]");
      return 0;
    }
    const std::string pair = args.get_or("pair", "fast-cyclone");
    const auto dash = pair.find('-');
    if (dash == std::string::npos) throw Error("--pair must look like fast-cyclone");
    const auto wv = side(pair.substr(0, dash));
    const auto rv = side(pair.substr(dash + 1));
    const size_t size = parse_size(args.get_or("size", "4MB"));
    const int64_t count = args.get_int("count", 50);
    // About 64 MB in flight by default, at most 64 samples: bounded memory for any sample size.
    const auto default_window = static_cast<long long>(std::clamp<size_t>((64u << 20) / size, 2, 64));
    const int64_t window = args.get_int("window", default_window);
    if (count <= 0 || window <= 0 || window > 4096)
      throw Error("--count must be positive, --window in 1..4096");
    const int domain = static_cast<int>(args.get_int("domain", 10 + getpid() % 200));
    const std::string profiles = args.get_or("profile-dir", transport::default_profile_dir());
    const std::string topic = "dnmap/bench_" + std::to_string(getpid());
    const auto qos = stream_qos(static_cast<int32_t>(window));
    // The reader holds more than the writer: its history never refuses a sample.
    const auto reader_qos = stream_qos(static_cast<int32_t>(8 * window));
    const bool same_process = args.flag("same-process");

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
          auto rp = transport::Participant::create(transport::loopback_config(rv, domain, profiles));
          auto reader = rp->create_reader<msg::TileUpdate>(topic, reader_qos);
          r = run_reader(reader, count, size);
        } catch (const std::exception& e) {
          std::fprintf(stderr, "dnmap_wire_bench reader: %s\n", e.what());
        }
        const bool ok = write(pipe_fd[1], &r, sizeof r) == static_cast<ssize_t>(sizeof r);
        _exit(ok ? 0 : 1);
      }
      close(pipe_fd[1]);
    }

    auto wp = transport::Participant::create(transport::loopback_config(wv, domain, profiles));
    std::unique_ptr<transport::Participant> rp;
    std::optional<transport::Reader<msg::TileUpdate>> reader;
    if (same_process) {
      rp = transport::Participant::create(transport::loopback_config(rv, domain, profiles));
      reader.emplace(rp->create_reader<msg::TileUpdate>(topic, reader_qos));
    }
    auto writer = wp->create_writer<msg::TileUpdate>(topic, qos);
    if (!writer.wait_matched(1, 15s)) throw Error("writer and reader did not match within 15 s");

    msg::TileUpdate tile;
    tile.payload.resize(size);
    for (size_t i = 0; i < size; ++i) tile.payload[i] = pattern(i);
    // Untimed warm-up sample (tile_version 0), acknowledged before the clock starts.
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
        tile.tile_version = static_cast<uint64_t>(i);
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
        "{\"pair\": \"%s\", \"processes\": %d, \"size_bytes\": %zu, \"count\": %lld, \"window\": %lld, "
        "\"received\": %lld, \"corrupt\": %lld, \"warmup_acked\": %s, \"seconds\": %.4f, \"samples_per_s\": "
        "%.1f, "
        "\"MB_per_s\": %.1f}\n",
        pair.c_str(), same_process ? 1 : 2, size, static_cast<long long>(count),
        static_cast<long long>(window), static_cast<long long>(result.received),
        static_cast<long long>(result.corrupt), warm_acked ? "true" : "false", seconds, rate,
        rate * static_cast<double>(size) / (1 << 20));
    return result.received == count && result.corrupt == 0 ? 0 : 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "dnmap_wire_bench: %s\n", e.what());
    return 2;
  }
}
