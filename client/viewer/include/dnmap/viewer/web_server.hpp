#pragma once
// The viewer's HTTP and WebSocket server (Boost.Beast, one I/O thread). GET serves the page and its
// scripts from memory (loaded at start: no path from a request ever reaches the file system) and
// /stats as JSON; /ws upgrades to the map stream. Every browser receives the current mesh of every
// region on connect, then each region's new mesh as it is made, and the latest state (JSON text).
//
// Bounded memory whatever the peers do: messages are shared between sessions (one copy per region);
// a session's queue holds at most one pending mesh per region and one pending state (a newer one
// replaces it in place); a session whose queue exceeds max_queue_bytes or whose write makes no progress
// for stall_seconds is disconnected; incoming messages are capped at max_incoming_bytes; connections
// beyond max_connections are refused.
#include <atomic>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <thread>

#include "dnmap/region_grid.hpp"

namespace dnmap::viewer {

struct WebConfig {
  std::string bind = "127.0.0.1";  // loopback unless told otherwise
  uint16_t port = 8090;            // 0: any free port (see WebServer::port())
  std::string web_dir;             // index.html, viewer.js
  std::string three_dir = "/usr/share/javascript/three";  // Debian's libjs-three
  size_t max_connections = 64;
  size_t max_queue_bytes = size_t(256) << 20;
  double stall_seconds = 10.0;
  size_t max_incoming_bytes = 4096;
  void validate() const;  // throws dnmap::Error naming the field
};

struct WebStats {
  uint64_t connections = 0, websockets = 0, websockets_open = 0, http_requests = 0, refused = 0;
  uint64_t messages_sent = 0, bytes_sent = 0, dropped_slow = 0, bad_frames = 0;
};

class WebServer {
 public:
  // Answers one text message from a browser (on the I/O thread); an empty answer sends nothing.
  using TextHandler = std::function<std::string(const std::string&)>;
  // `extra_stats` adds members to /stats (a JSON object's members without braces, may be empty).
  WebServer(WebConfig config, TextHandler on_text, std::function<std::string()> extra_stats = {});
  ~WebServer();
  WebServer(const WebServer&) = delete;
  WebServer& operator=(const WebServer&) = delete;

  uint16_t port() const { return port_; }
  std::string url() const;
  // Thread-safe. The region's latest message (mesh or removal) replaces the one held and goes to every
  // browser; the state goes to every browser and to each new one.
  void put_region(const RegionKey& region, std::shared_ptr<const std::string> message);
  void put_state(std::string json);
  WebStats stats() const;
  std::string stats_json() const;

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
  uint16_t port_ = 0;
  std::thread thread_;
};

}  // namespace dnmap::viewer
