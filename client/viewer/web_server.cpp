#include "dnmap/viewer/web_server.hpp"

#include <utility>  // before Asio: Boost 1.74 uses std::exchange without it under C++20
#include <boost/asio.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <chrono>
#include <deque>
#include <fstream>
#include <future>
#include <optional>
#include <set>
#include <sstream>

#include "dnmap/types.hpp"

namespace dnmap::viewer {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
using tcp = asio::ip::tcp;
using Clock = std::chrono::steady_clock;

void WebConfig::validate() const {
  boost::system::error_code ec;
  asio::ip::make_address(bind, ec);
  if (ec) throw Error("viewer.bind: '" + bind + "' is not an IP address");
  if (max_connections < 1 || max_connections > 10000) throw Error("viewer.max_connections must be in [1, 10000]");
  if (max_queue_bytes < (1u << 20)) throw Error("viewer.max_queue_bytes must be at least 1 MiB");
  if (!(stall_seconds > 0 && stall_seconds <= 3600)) throw Error("viewer.stall_seconds must be in (0, 3600]");
  if (max_incoming_bytes < 64 || max_incoming_bytes > (1u << 20))
    throw Error("viewer.max_incoming_bytes must be in [64, 1 MiB]");
}

namespace {

struct Asset {
  std::string type, body;
};

std::string read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error("viewer: cannot read '" + path + "' (web assets; --web-dir, --three-dir)");
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

struct Item {
  std::shared_ptr<const std::string> data;
  bool binary = false;
  int slot = 0;  // 0: a reply, 1: the state, 2: a region mesh
  RegionKey region;
};

}  // namespace

class WsSession;

// Lifetime: handlers and sessions point at the Impl without owning it (a shared_ptr there would be a
// cycle through the io_context's queued handlers, which leaks every session still queued at shutdown).
// ~WebServer stops and joins the I/O thread, then destroys the Impl; destroying `io` destroys the queued
// handlers and with them the sessions they hold. Members are declared so that what those sessions touch
// while they die (the counters) outlives `io`, and the I/O objects (acceptor, timer, sessions) die first.
struct WebServer::Impl {
  WebConfig config;
  TextHandler on_text;
  std::function<std::string()> extra_stats;
  std::map<std::string, Asset> assets;
  // Read by stats() from any thread.
  std::atomic<uint64_t> connections{0}, open{0}, websockets{0}, websockets_open{0}, http_requests{0},
      refused{0}, messages_sent{0}, bytes_sent{0}, dropped_slow{0}, bad_frames{0};
  asio::io_context io;
  tcp::acceptor acceptor{io};
  asio::steady_timer watchdog{io};
  // Touched on the I/O thread only.
  std::map<RegionKey, std::shared_ptr<const std::string>> regions;
  std::shared_ptr<const std::string> state;
  std::set<std::shared_ptr<WsSession>> sessions;

  void accept();
  void check_stalls();
  void add(const std::shared_ptr<WsSession>& s);
  void remove(const std::shared_ptr<WsSession>& s) { sessions.erase(s); }
  WebStats stats() const {
    return {connections, websockets, websockets_open, http_requests, refused,
            messages_sent, bytes_sent, dropped_slow, bad_frames};
  }
  std::string stats_json() const;
};

namespace {

// Counts an open connection for its lifetime.
struct ConnectionToken {
  WebServer::Impl* server;
  explicit ConnectionToken(WebServer::Impl* s) : server(s) { ++server->open; }
  ~ConnectionToken() { --server->open; }
  ConnectionToken(const ConnectionToken&) = delete;
  ConnectionToken& operator=(const ConnectionToken&) = delete;
};

}  // namespace

class WsSession : public std::enable_shared_from_this<WsSession> {
 public:
  WsSession(WebServer::Impl* server, beast::tcp_stream&& stream, std::unique_ptr<ConnectionToken> token)
      : server_(server), ws_(std::move(stream)), token_(std::move(token)) {}

  void start(http::request<http::string_body> req) {
    beast::get_lowest_layer(ws_).expires_never();
    auto timeouts = websocket::stream_base::timeout::suggested(beast::role_type::server);
    timeouts.idle_timeout = std::chrono::seconds(60);
    timeouts.keep_alive_pings = true;
    ws_.set_option(timeouts);
    ws_.read_message_max(server_->config.max_incoming_bytes);
    ws_.async_accept(req, [self = shared_from_this()](beast::error_code ec) {
      if (ec) return;
      ++self->server_->websockets;
      ++self->server_->websockets_open;
      self->open_ = true;
      self->server_->add(self);
      self->read();
    });
  }

  ~WsSession() { mark_closed(); }

  void send(Item item) {
    if (closed_) return;
    // A queued (not in-flight) message of the same slot is replaced in place: at most one per region.
    if (item.slot != 0) {
      for (size_t i = writing_ ? 1 : 0; i < queue_.size(); ++i) {
        auto& q = queue_[i];
        if (q.slot == item.slot && (item.slot == 1 || q.region == item.region)) {
          queued_bytes_ += item.data->size() - q.data->size();
          q = std::move(item);
          return;
        }
      }
    }
    queued_bytes_ += item.data->size();
    queue_.push_back(std::move(item));
    if (queued_bytes_ > server_->config.max_queue_bytes) return drop("send queue over its bound");
    if (!writing_) write_next();
  }

  // A write that has not completed for this long means the browser does not read.
  bool stalled(Clock::time_point now) const {
    return writing_ &&
           std::chrono::duration<double>(now - write_started_).count() > server_->config.stall_seconds;
  }

  void drop(const char* why) {
    if (closed_) return;
    mark_closed();
    ++server_->dropped_slow;
    std::fprintf(stderr, "[dnmap-viewer] disconnecting a browser: %s\n", why);
    beast::error_code ec;
    beast::get_lowest_layer(ws_).socket().close(ec);  // cancels the pending read and write
    server_->remove(shared_from_this());
  }

 private:
  void read() {
    ws_.async_read(in_, [self = shared_from_this()](beast::error_code ec, size_t) {
      if (ec) return self->fail(ec);
      if (!self->ws_.got_text()) {
        ++self->server_->bad_frames;
        self->mark_closed();
        self->ws_.async_close(websocket::close_code::policy_error, [self](beast::error_code) {});
        self->server_->remove(self);
        return;
      }
      std::string text = beast::buffers_to_string(self->in_.data());
      self->in_.consume(self->in_.size());
      std::string reply;
      try {
        reply = self->server_->on_text ? self->server_->on_text(text) : std::string();
      } catch (const std::exception& e) {
        ++self->server_->bad_frames;
        reply = std::string("{\"type\": \"error\", \"error\": \"bad message\"}");
      }
      if (!reply.empty()) self->send({std::make_shared<const std::string>(std::move(reply)), false, 0, {}});
      self->read();
    });
  }

  void fail(beast::error_code ec) {
    // A protocol error (a malformed frame, a bad opcode, an over-long message): Beast has failed the
    // connection as RFC 6455 asks. A browser that closes or goes away is not one.
    if (ec.category() == beast::error_code(websocket::error::bad_opcode).category() && ec != websocket::error::closed)
      ++server_->bad_frames;
    if (!closed_) {
      mark_closed();
      server_->remove(shared_from_this());
    }
  }

  // The session is closed from here on: no more sends, and it no longer counts as an open websocket,
  // whenever its last pending handler lets it go.
  void mark_closed() {
    closed_ = true;
    if (open_) --server_->websockets_open;
    open_ = false;
  }

  void write_next() {
    writing_ = true;
    write_started_ = Clock::now();
    const Item& item = queue_.front();
    ws_.binary(item.binary);
    ws_.async_write(asio::buffer(*item.data), [self = shared_from_this()](beast::error_code ec, size_t n) {
      self->writing_ = false;
      self->queued_bytes_ -= self->queue_.front().data->size();
      self->queue_.pop_front();
      if (ec) return self->fail(ec);
      ++self->server_->messages_sent;
      self->server_->bytes_sent += n;
      if (!self->queue_.empty() && !self->closed_) self->write_next();
    });
  }

  WebServer::Impl* server_;
  websocket::stream<beast::tcp_stream> ws_;
  std::unique_ptr<ConnectionToken> token_;
  beast::flat_buffer in_;
  std::deque<Item> queue_;
  size_t queued_bytes_ = 0;
  bool writing_ = false, closed_ = false, open_ = false;
  Clock::time_point write_started_;
};

namespace {

class HttpSession : public std::enable_shared_from_this<HttpSession> {
 public:
  HttpSession(WebServer::Impl* server, tcp::socket&& socket)
      : server_(server), stream_(std::move(socket)), token_(std::make_unique<ConnectionToken>(server_)) {}

  void read() {
    parser_.emplace();
    parser_->body_limit(server_->config.max_incoming_bytes);
    parser_->header_limit(16 * 1024);
    stream_.expires_after(std::chrono::seconds(30));
    http::async_read(stream_, buffer_, *parser_, [self = shared_from_this()](beast::error_code ec, size_t) {
      if (ec) return;  // closed, timed out or malformed: the connection ends
      self->handle(self->parser_->release());
    });
  }

 private:
  void handle(http::request<http::string_body> req) {
    ++server_->http_requests;
    if (websocket::is_upgrade(req)) {
      if (req.target() != "/ws") return reply(http::status::not_found, "text/plain", "no such stream\n", req);
      std::make_shared<WsSession>(server_, std::move(stream_), std::move(token_))->start(std::move(req));
      return;
    }
    if (req.method() != http::verb::get && req.method() != http::verb::head)
      return reply(http::status::method_not_allowed, "text/plain", "GET only\n", req);
    std::string target(req.target());
    target = target.substr(0, target.find('?'));
    if (target == "/stats") return reply(http::status::ok, "application/json", server_->stats_json() + "\n", req);
    const auto it = server_->assets.find(target);
    if (it == server_->assets.end()) return reply(http::status::not_found, "text/plain", "not found\n", req);
    reply(http::status::ok, it->second.type, it->second.body, req);
  }


  void reply(http::status status, const std::string& type, const std::string& body,
             const http::request<http::string_body>& req) {
    auto res = std::make_shared<http::response<http::string_body>>(status, req.version());
    res->set(http::field::server, "dnmap-viewer");
    res->set(http::field::content_type, type);
    res->set(http::field::cache_control, "no-store");
    res->keep_alive(req.keep_alive());
    if (req.method() != http::verb::head) res->body() = body;
    res->prepare_payload();
    if (req.method() == http::verb::head) res->content_length(body.size());
    http::async_write(stream_, *res, [self = shared_from_this(), res](beast::error_code ec, size_t) {
      if (ec || !res->keep_alive()) {
        beast::error_code ignored;
        self->stream_.socket().shutdown(tcp::socket::shutdown_send, ignored);
        return;
      }
      self->read();
    });
  }

  WebServer::Impl* server_;
  beast::tcp_stream stream_;
  std::unique_ptr<ConnectionToken> token_;
  beast::flat_buffer buffer_;
  std::optional<http::request_parser<http::string_body>> parser_;
};

}  // namespace

void WebServer::Impl::accept() {
  acceptor.async_accept([self = this](beast::error_code ec, tcp::socket socket) {
    if (ec == asio::error::operation_aborted) return;
    if (!ec) {
      ++self->connections;
      if (self->open >= self->config.max_connections) {
        ++self->refused;
        beast::error_code ignored;
        socket.close(ignored);
      } else {
        std::make_shared<HttpSession>(self, std::move(socket))->read();
      }
    }
    self->accept();
  });
}

void WebServer::Impl::check_stalls() {
  watchdog.expires_after(std::chrono::milliseconds(500));
  watchdog.async_wait([self = this](beast::error_code ec) {
    if (ec) return;
    const auto now = Clock::now();
    std::vector<std::shared_ptr<WsSession>> stalled;
    for (const auto& s : self->sessions)
      if (s->stalled(now)) stalled.push_back(s);
    for (const auto& s : stalled) s->drop("it has not read for stall_seconds");
    self->check_stalls();
  });
}

void WebServer::Impl::add(const std::shared_ptr<WsSession>& s) {
  sessions.insert(s);
  // A browser that connects late gets the current map at once, then the state.
  for (const auto& [key, message] : regions) s->send({message, true, 2, key});
  if (state) s->send({state, false, 1, {}});
}

WebServer::WebServer(WebConfig config, TextHandler on_text, std::function<std::string()> extra_stats)
    : impl_(std::make_unique<Impl>()) {
  config.validate();
  impl_->config = config;
  impl_->on_text = std::move(on_text);
  impl_->extra_stats = std::move(extra_stats);
  impl_->assets["/"] = {"text/html; charset=utf-8", read_file(config.web_dir + "/index.html")};
  impl_->assets["/index.html"] = impl_->assets["/"];
  impl_->assets["/viewer.js"] = {"text/javascript", read_file(config.web_dir + "/viewer.js")};
  impl_->assets["/three/three.min.js"] = {"text/javascript", read_file(config.three_dir + "/build/three.min.js")};
  impl_->assets["/three/OrbitControls.js"] = {
      "text/javascript", read_file(config.three_dir + "/examples/js/controls/OrbitControls.js")};
  const tcp::endpoint endpoint(asio::ip::make_address(config.bind), config.port);
  beast::error_code ec;
  impl_->acceptor.open(endpoint.protocol(), ec);
  if (!ec) impl_->acceptor.set_option(asio::socket_base::reuse_address(true), ec);
  if (!ec) impl_->acceptor.bind(endpoint, ec);
  if (!ec) impl_->acceptor.listen(asio::socket_base::max_listen_connections, ec);
  if (ec)
    throw Error("viewer: cannot listen on " + config.bind + ":" + std::to_string(config.port) + ": " + ec.message());
  port_ = impl_->acceptor.local_endpoint().port();
  impl_->accept();
  impl_->check_stalls();
  thread_ = std::thread([impl = impl_.get()] { impl->io.run(); });
}

WebServer::~WebServer() {
  std::promise<void> closed;
  asio::post(impl_->io, [impl = impl_.get(), &closed] {
    beast::error_code ec;
    impl->acceptor.close(ec);
    impl->watchdog.cancel();
    for (const auto& s : std::vector(impl->sessions.begin(), impl->sessions.end())) s->drop("the viewer stops");
    closed.set_value();
  });
  closed.get_future().wait_for(std::chrono::seconds(2));
  impl_->io.stop();
  thread_.join();
  impl_.reset();  // after the thread: destroys the handlers still queued and the sessions they hold
}

std::string WebServer::url() const {
  const std::string& b = impl_->config.bind;
  const std::string host = b == "0.0.0.0" ? "127.0.0.1" : b.find(':') != std::string::npos ? "[" + b + "]" : b;
  return "http://" + host + ":" + std::to_string(port_) + "/";
}

void WebServer::put_region(const RegionKey& region, std::shared_ptr<const std::string> message) {
  asio::post(impl_->io, [impl = impl_.get(), region, message = std::move(message)] {
    if (!message->empty() && (*message)[0] == 2)  // a removal: late browsers need not hear of the region
      impl->regions.erase(region);
    else
      impl->regions[region] = message;
    for (const auto& s : std::vector(impl->sessions.begin(), impl->sessions.end())) s->send({message, true, 2, region});
  });
}

void WebServer::put_state(std::string json) {
  auto message = std::make_shared<const std::string>(std::move(json));
  asio::post(impl_->io, [impl = impl_.get(), message] {
    impl->state = message;
    for (const auto& s : std::vector(impl->sessions.begin(), impl->sessions.end())) s->send({message, false, 1, {}});
  });
}

WebStats WebServer::stats() const { return impl_->stats(); }
std::string WebServer::stats_json() const { return impl_->stats_json(); }

std::string WebServer::Impl::stats_json() const {
  const WebStats s = stats();
  char line[512];
  std::snprintf(line, sizeof line,
                "\"connections\": %llu, \"websockets\": %llu, \"websockets_open\": %llu, \"http_requests\": %llu, "
                "\"refused\": %llu, \"messages_sent\": %llu, \"bytes_sent\": %llu, \"dropped_slow\": %llu, "
                "\"bad_frames\": %llu",
                (unsigned long long)s.connections, (unsigned long long)s.websockets,
                (unsigned long long)s.websockets_open, (unsigned long long)s.http_requests,
                (unsigned long long)s.refused, (unsigned long long)s.messages_sent,
                (unsigned long long)s.bytes_sent, (unsigned long long)s.dropped_slow,
                (unsigned long long)s.bad_frames);
  const std::string extra = extra_stats ? extra_stats() : std::string();
  return "{" + std::string(line) + (extra.empty() ? "" : ", " + extra) + "}";
}

}  // namespace dnmap::viewer
