// The viewer's WebSocket stream, end to end over loopback TCP with a Beast client: every region on
// connect, an update after a tile changes, a late browser gets the current map, queries answered from the
// tiles; and the bad peers (a malformed frame, a browser that never reads, many browsers at once).
// Tiles are analytic planes, so the oracle is exact: every meshed vertex lies on its region's plane.
#include <gtest/gtest.h>

#include <utility>  // before Asio: Boost 1.74 uses std::exchange without it under C++20
#include <boost/asio.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/websocket.hpp>
#include <chrono>
#include <map>
#include <thread>

#include "dnmap/viewer/mesh_codec.hpp"
#include "dnmap/viewer/viewer.hpp"

namespace dnmap::viewer {
namespace {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace websocket = beast::websocket;
using tcp = asio::ip::tcp;
using namespace std::chrono_literals;

constexpr double kRegion = 10.0;
constexpr float kLeaf = 0.25f;

// z = height over the region's square grown by the margin, observed within 1 m of the plane.
class PlaneTile : public SdfField {
 public:
  PlaneTile(const RegionKey& key, float height) : height_(height) {
    min_ = Vec3i(static_cast<int>(std::floor((key.x * kRegion - 1.0) / kLeaf)),
                 static_cast<int>(std::floor((key.y * kRegion - 1.0) / kLeaf)),
                 static_cast<int>(std::floor((height - 1.0f) / kLeaf)));
    max_ = Vec3i(static_cast<int>(std::ceil(((key.x + 1) * kRegion + 1.0) / kLeaf)),
                 static_cast<int>(std::ceil(((key.y + 1) * kRegion + 1.0) / kLeaf)),
                 static_cast<int>(std::ceil((height + 1.0f) / kLeaf)));
  }
  void query(std::span<const Vec3f> p, std::span<float> sdf, std::span<uint8_t> observed) const override {
    for (size_t i = 0; i < p.size(); ++i) {
      sdf[i] = p[i].z() - height_;
      const Vec3f v = p[i] / kLeaf;
      observed[i] = v.x() >= min_.x() && v.y() >= min_.y() && v.z() >= min_.z() && v.x() < max_.x() &&
                    v.y() < max_.y() && v.z() < max_.z();
    }
  }
  void query_gradient(std::span<const Vec3f> p, std::span<float> sdf, std::span<Vec3f> g,
                      std::span<uint8_t> observed) const override {
    query(p, sdf, observed);
    for (auto& v : g) v = Vec3f(0, 0, 1);
  }
  float leaf_size() const override { return kLeaf; }
  void for_each_leaf(const std::function<void(const Vec3i&)>& visit) const override {
    for (int x = min_.x(); x < max_.x(); ++x)
      for (int y = min_.y(); y < max_.y(); ++y)
        for (int z = min_.z(); z < max_.z(); ++z) visit(Vec3i(x, y, z));
  }

 private:
  float height_;
  Vec3i min_, max_;
};

struct Browser {
  asio::io_context io;
  websocket::stream<beast::tcp_stream> ws{io};
  beast::flat_buffer buffer;
  bool ok = true;

  explicit Browser(uint16_t port) {
    beast::get_lowest_layer(ws).connect(tcp::endpoint(asio::ip::make_address("127.0.0.1"), port));
    ws.handshake("127.0.0.1", "/ws");
    ws.read_message_max(64 << 20);
  }
  // The next message (binary: true when it is a region mesh), or nothing within the timeout.
  std::optional<std::pair<bool, std::string>> next(std::chrono::milliseconds timeout = 20s) {
    if (!ok) return std::nullopt;
    bool done = false;
    beast::error_code error;
    ws.async_read(buffer, [&](beast::error_code ec, size_t) { done = true, error = ec; });
    io.restart();
    io.run_for(timeout);
    if (!done) {
      beast::get_lowest_layer(ws).cancel();
      io.restart();
      io.run_for(1s);
      ok = false;
      return std::nullopt;
    }
    if (error) {
      ok = false;
      return std::nullopt;
    }
    std::pair<bool, std::string> m{ws.got_binary(), beast::buffers_to_string(buffer.data())};
    buffer.consume(buffer.size());
    return m;
  }
  void send(const std::string& text) {
    ws.text(true);
    ws.write(asio::buffer(text));
  }
  // Reads until the regions held match `want` (region -> tile version) or the timeout passes.
  std::map<RegionKey, RegionMesh> collect(const std::map<RegionKey, uint64_t>& want, std::chrono::seconds timeout = 30s) {
    std::map<RegionKey, RegionMesh> held;
    const auto until = std::chrono::steady_clock::now() + timeout;
    auto complete = [&] {
      if (held.size() != want.size()) return false;
      for (const auto& [k, v] : want)
        if (!held.count(k) || held.at(k).tile_version != v) return false;
      return true;
    };
    while (!complete() && std::chrono::steady_clock::now() < until) {
      const auto m = next(std::chrono::duration_cast<std::chrono::milliseconds>(until - std::chrono::steady_clock::now()));
      if (!m) break;
      if (!m->first) continue;  // the state (JSON)
      RegionMesh r = decode_region_message(m->second);
      if (r.removed)
        held.erase(r.region);
      else
        held[r.region] = std::move(r);
    }
    return held;
  }
};

class ViewerStream : public ::testing::Test {
 protected:
  ViewerStream() : grid_(kRegion, 1.0), tiles_(grid_) {}

  std::unique_ptr<Viewer> start(WebConfig web = {}) {
    ViewerConfig config;
    config.web = web;
    config.web.port = 0;
    config.web.web_dir = DNMAP_SOURCE_DIR "/client/viewer/web";
    config.mesher.resolution = 0.25f;
    config.mesher.min_component_triangles = 0;
    return std::make_unique<Viewer>(tiles_, config);
  }
  void put(Viewer& v, const RegionKey& key, uint64_t version, float height) {
    ASSERT_TRUE(tiles_.put(key, {std::make_shared<PlaneTile>(key, height), version, 1, 100}));
    heights_[key] = height;
    versions_[key] = version;
    v.tile_changed(key, version);
  }
  void put_all(Viewer& v) {
    for (int x = 0; x < 2; ++x)
      for (int y = -1; y < 1; ++y) put(v, {x, y}, 1, 1.0f + 0.5f * x);
  }
  // Every vertex on its region's plane (the quantisation step and the border blend allow a little),
  // within the region's square, and the mesh covers most of the square.
  void check(const std::map<RegionKey, RegionMesh>& held) {
    ASSERT_EQ(held.size(), versions_.size());
    for (const auto& [key, m] : held) {
      SCOPED_TRACE("region " + std::to_string(key.x) + "," + std::to_string(key.y));
      EXPECT_EQ(m.tile_version, versions_.at(key));
      ASSERT_GT(m.triangles.size(), 1000u);
      const Aabb square = grid_.bounds(key);
      size_t interior = 0;
      for (size_t i = 0; i < m.positions.size(); ++i) {
        const Vec3f& p = m.positions[i];
        EXPECT_GE(p.x(), square.min.x() - 1e-3f);
        EXPECT_LE(p.x(), square.max.x() + 1e-3f);
        const bool far_from_border = p.x() > square.min.x() + 1 && p.x() < square.max.x() - 1 &&
                                     p.y() > square.min.y() + 1 && p.y() < square.max.y() - 1;
        if (!far_from_border) continue;
        ++interior;
        ASSERT_NEAR(p.z(), heights_.at(key), 0.01f);
        ASSERT_GT(m.normals[i].z(), 0.98f);
      }
      EXPECT_GT(interior, m.positions.size() / 2);
    }
  }

  RegionGrid grid_;
  client::TileSet tiles_;
  std::map<RegionKey, float> heights_;
  std::map<RegionKey, uint64_t> versions_;
};

TEST_F(ViewerStream, EveryRegionThenUpdatesThenLateBrowserGetsTheCurrentMap) {
  auto viewer = start();
  put_all(*viewer);
  Browser a(viewer->port());
  check(a.collect(versions_));

  put(*viewer, {1, -1}, 2, 3.0f);  // a new version of one region: only it is sent again
  const auto before = viewer->web().stats().messages_sent;
  auto update = a.collect({{{1, -1}, 2}});
  ASSERT_EQ(update.size(), 1u);
  EXPECT_EQ(update.begin()->second.tile_version, 2u);
  EXPECT_LE(viewer->web().stats().messages_sent - before, 3u);  // the mesh and perhaps a state

  Browser late(viewer->port());
  check(late.collect(versions_));

  // A click's query, answered from the tiles: the plane's distance and gradient.
  late.send(R"({"type": "query", "p": [2.5, -7.5, 1.75]})");
  std::optional<std::pair<bool, std::string>> reply;
  while ((reply = late.next(10s)) && (reply->first || reply->second.find("\"query\"") == std::string::npos)) {
  }
  ASSERT_TRUE(reply);
  EXPECT_NE(reply->second.find("\"sdf\": 0.7500"), std::string::npos) << reply->second;
  EXPECT_NE(reply->second.find("\"gradient\": [0.0000, 0.0000, 1.0000]"), std::string::npos) << reply->second;
  EXPECT_NE(reply->second.find("\"observed\": true"), std::string::npos) << reply->second;
  late.send("{not json");
  while ((reply = late.next(10s)) && reply->second.find("\"error\"") == std::string::npos) {
  }
  ASSERT_TRUE(reply) << "the viewer answers a malformed message and keeps the connection";

  // A removed region is removed in the browsers too.
  ASSERT_TRUE(tiles_.remove({0, 0}));
  versions_.erase({0, 0});
  viewer->tile_changed({0, 0}, 3);
  bool removed = false;
  while (auto m = a.next(20s)) {
    if (!m->first) continue;
    const RegionMesh r = decode_region_message(m->second);
    if ((removed = r.removed && r.region == RegionKey{0, 0})) break;
  }
  EXPECT_TRUE(removed);
  Browser after(viewer->port());
  EXPECT_EQ(after.collect(versions_).size(), 3u);  // a removal message is not a region
}

TEST_F(ViewerStream, MalformedFrameClosesOnlyThatBrowser) {
  auto viewer = start();
  put_all(*viewer);
  ASSERT_TRUE(viewer->mesher().wait_idle(60s));
  {
    Browser bad(viewer->port());
    // An unmasked frame with reserved bits and opcode 0xB: a protocol error (RFC 6455 5.2).
    const unsigned char garbage[] = {0xFB, 0x05, 'h', 'e', 'l', 'l', 'o'};
    asio::write(beast::get_lowest_layer(bad.ws).socket(), asio::buffer(garbage));
    while (bad.next(10s)) {
    }
    // A binary frame from a browser is refused as well.
    Browser binary(viewer->port());
    binary.ws.binary(true);
    binary.ws.write(asio::buffer(std::string("\x01\x02\x03", 3)));
    while (binary.next(10s)) {
    }
  }
  EXPECT_GE(viewer->web().stats().bad_frames, 2u);
  Browser good(viewer->port());
  check(good.collect(versions_));
}

TEST_F(ViewerStream, BrowserThatNeverReadsIsDisconnectedAndOthersAreServed) {
  WebConfig web;
  web.stall_seconds = 1.0;
  auto viewer = start(web);
  put_all(*viewer);
  ASSERT_TRUE(viewer->mesher().wait_idle(60s));
  Browser silent(viewer->port());  // never reads
  // Keep the map changing until the socket buffers are full and the viewer gives up on the browser.
  uint64_t version = 2;
  const auto until = std::chrono::steady_clock::now() + 60s;
  while (viewer->web().stats().dropped_slow == 0 && std::chrono::steady_clock::now() < until) {
    put(*viewer, {static_cast<int>(version % 2), -static_cast<int>((version / 2) % 2)}, version,
        1.0f + 0.01f * static_cast<float>(version));
    ++version;
    ASSERT_TRUE(viewer->mesher().wait_idle(60s));
  }
  EXPECT_EQ(viewer->web().stats().dropped_slow, 1u);
  EXPECT_EQ(viewer->web().stats().websockets_open, 0u);
  Browser good(viewer->port());
  check(good.collect(versions_));
}

TEST_F(ViewerStream, TwentyBrowsersAtOnceAndBeyondTheLimitRefused) {
  WebConfig web;
  web.max_connections = 24;
  auto viewer = start(web);
  put_all(*viewer);
  std::vector<std::unique_ptr<Browser>> browsers;
  for (int i = 0; i < 20; ++i) browsers.push_back(std::make_unique<Browser>(viewer->port()));
  for (auto& b : browsers) check(b->collect(versions_));
  EXPECT_EQ(viewer->web().stats().websockets_open, 20u);
  // Ten more: four fit under the limit, the others are refused at once, and the twenty stay served.
  int refused = 0;
  std::vector<std::unique_ptr<Browser>> more;
  for (int i = 0; i < 10; ++i) {
    try {
      more.push_back(std::make_unique<Browser>(viewer->port()));
    } catch (const std::exception&) {
      ++refused;
    }
  }
  EXPECT_EQ(refused, 6);
  EXPECT_EQ(viewer->web().stats().refused, 6u);
  put(*viewer, {0, 0}, 2, 2.0f);
  for (auto& b : browsers) EXPECT_EQ(b->collect({{{0, 0}, 2}}).size(), 1u);
}

TEST(ViewerCodec, RoundTripWithinHalfAStep) {
  TriangleMesh mesh;
  for (int i = 0; i < 70000; ++i) mesh.vertices.push_back(Vec3f(0.001f * i, std::sin(0.01f * i), 3.0f));
  for (int i = 0; i + 2 < 70000; i += 3) mesh.triangles.push_back(Eigen::Vector3i(i, i + 1, i + 2));
  const RegionMesh m = decode_region_message(encode_region_mesh({-3, 7}, 42, mesh));  // 32-bit indices
  EXPECT_EQ(m.region, (RegionKey{-3, 7}));
  EXPECT_EQ(m.tile_version, 42u);
  ASSERT_EQ(m.positions.size(), mesh.vertices.size());
  ASSERT_EQ(m.triangles, mesh.triangles);
  for (size_t i = 0; i < m.positions.size(); ++i)
    for (int k = 0; k < 3; ++k) ASSERT_LE(std::abs(m.positions[i][k] - mesh.vertices[i][k]), 0.5f * m.step[k] + 1e-5f);
  std::string truncated = encode_region_mesh({0, 0}, 1, mesh);
  truncated.resize(truncated.size() - 1);
  EXPECT_THROW(decode_region_message(truncated), Error);
  EXPECT_TRUE(decode_region_message(encode_region_removed({1, 2}, 5)).removed);
}

}  // namespace
}  // namespace dnmap::viewer
