#include "app/viewer/view_server.h"

#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/signal_set.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>

#include <atomic>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <deque>
#include <optional>
#include <random>
#include <string_view>
#include <vector>

#include "app/viewer/view_page.h"  // generated: kPageHtml
#include "app/viewer/view_session.h"
#include "core/error.h"
#include "core/version.h"

namespace lgtsim::viewer {

namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
namespace net = boost::asio;
using tcp = net::ip::tcp;
using error_code = beast::error_code;

const std::string& PageHtml() {
  static const std::string page(kPageHtml);
  return page;
}

namespace {

constexpr size_t kMaxMessageBytes = 64 * 1024;  // the page's messages are some 100 bytes
constexpr size_t kMaxQueued = 4096;             // writes waiting: beyond, the peer is not reading
constexpr size_t kMaxRequestBytes = 64 * 1024;

// What every connection shares: the scene, its sharp JPEG, the hello message.
struct Shared {
  std::shared_ptr<const RgbdScene> scene;
  std::map<std::string, std::string> initial;
  int quality = 95;
  bool pipelined = true;
  std::shared_ptr<const std::string> hello, input_jpeg;
  FrameLoopReaper* reaper = nullptr;  // ends a closed connection's loop off the network thread
  net::ip::address bound;             // what Host must name (view_server.h)
  int port = 0;
  std::string token;
  int max_clients = 8;
  mutable std::atomic<int> clients{0};  // open WebSockets
};

// 128 bits from std::random_device (the kernel's getrandom) as 32 hex digits.
std::string RandomToken() {
  std::random_device random;
  std::string token;
  for (int i = 0; i < 4; ++i) {
    char word[9];
    std::snprintf(word, sizeof word, "%08x", static_cast<unsigned>(random()));
    token += word;
  }
  return token;
}

// The value of `key` in the target's query (?a=1&key=v), if present.
std::optional<std::string_view> QueryValue(std::string_view target, std::string_view key) {
  const size_t q = target.find('?');
  if (q == std::string_view::npos) return std::nullopt;
  std::string_view query = target.substr(q + 1);
  while (!query.empty()) {
    const size_t amp = query.find('&');
    const std::string_view pair = query.substr(0, amp);
    if (pair.size() > key.size() && pair.substr(0, key.size()) == key && pair[key.size()] == '=')
      return pair.substr(key.size() + 1);
    if (amp == std::string_view::npos) break;
    query.remove_prefix(amp + 1);
  }
  return std::nullopt;
}

std::string_view TargetOf(const http::request<http::string_body>& request) {
  return {request.target().data(), request.target().size()};
}

std::string_view PathOf(std::string_view target) { return target.substr(0, target.find('?')); }

// Compares in time independent of where the strings differ.
bool SameToken(std::string_view a, std::string_view b) {
  if (a.size() != b.size()) return false;
  unsigned char diff = 0;
  for (size_t i = 0; i < a.size(); ++i) diff |= static_cast<unsigned char>(a[i] ^ b[i]);
  return diff == 0;
}

// Host names the address the server is bound to (an IP literal, or localhost
// when bound to the loopback) and its port: a page on another domain that
// resolves to 127.0.0.1 (DNS rebinding) sends its own domain.
bool HostIsBound(std::string_view host, const Shared& s) {
  std::string_view name = host, port;
  if (!host.empty() && host.front() == '[') {
    const size_t close = host.find(']');
    if (close == std::string_view::npos) return false;
    name = host.substr(1, close - 1);
    const std::string_view rest = host.substr(close + 1);
    if (!rest.empty() && rest.front() != ':') return false;
    if (!rest.empty()) port = rest.substr(1);
  } else if (const size_t colon = host.rfind(':'); colon != std::string_view::npos) {
    name = host.substr(0, colon);
    port = host.substr(colon + 1);
  }
  if ((port.empty() ? std::string_view("80") : port) != std::to_string(s.port)) return false;
  if (name == "localhost") return s.bound.is_loopback() || s.bound.is_unspecified();
  error_code ec;
  const net::ip::address address = net::ip::make_address(std::string(name), ec);
  return !ec && (s.bound.is_unspecified() || address == s.bound);
}

// Why the request is refused, "" when it is not (view_server.h).
std::string Refusal(const http::request<http::string_body>& request, const Shared& s) {
  const std::string host(request[http::field::host]), origin(request[http::field::origin]);
  if (!HostIsBound(host, s)) return "Host '" + host + "' is not the address this server listens on";
  if (!origin.empty() && origin != "http://" + host)
    return "Origin '" + origin + "' is not this server's page (http://" + host + ")";
  const std::optional<std::string_view> token = QueryValue(TargetOf(request), "token");
  if (!token) return "no token: open the URL that lgtsim view printed (it ends in /?token=...)";
  if (!SameToken(*token, s.token)) return "wrong token: open the URL that lgtsim view printed";
  return "";
}

// One WebSocket connection: its parameters, its render thread, its writes.
class Socket : public std::enable_shared_from_this<Socket> {
 public:
  Socket(tcp::socket socket, std::shared_ptr<const Shared> shared)
      : ws_(std::move(socket)), shared_(std::move(shared)) {
    ++shared_->clients;
  }
  ~Socket() {
    StopFrames();
    --shared_->clients;
  }

  void Start(http::request<http::string_body> request) {
    ws_.set_option(websocket::stream_base::timeout::suggested(beast::role_type::server));
    ws_.read_message_max(kMaxMessageBytes);
    ws_.async_accept(request, beast::bind_front_handler(&Socket::OnAccept, shared_from_this()));
  }

  // Hands the render loop to the reaper: no frame is begun or sent after
  // this, and the caller (the network thread) does not wait for the one in
  // progress.
  void StopFrames() { shared_->reaper->Retire(std::move(loop_)); }

 private:
  struct Out {
    std::shared_ptr<const std::string> data;
    bool binary = false, frame = false;
  };

  void OnAccept(error_code ec) {
    if (ec) return;
    params_.emplace(shared_->scene, shared_->initial);
    const std::weak_ptr<Socket> weak = weak_from_this();
    const auto exec = ws_.get_executor();
    loop_ = std::make_unique<FrameLoop>(
        [weak, exec](Frame f) {
          net::post(exec, [weak, f = std::make_shared<Frame>(std::move(f))] {
            if (const auto s = weak.lock()) s->SendFrame(*f);
          });
        },
        [weak, exec](const std::string& message) {
          net::post(exec, [weak, message] {
            if (const auto s = weak.lock()) s->SendError("render failed: " + message);
          });
        },
        shared_->quality, shared_->pipelined ? 3 : 2, shared_->pipelined);
    Queue({shared_->hello});
    Queue({Text({{"type", "input"}})});
    Queue({shared_->input_jpeg, true});
    Queue({Text(StateJson(*params_->current()))});
    loop_->Submit(params_->current());
    Read();
  }

  void Read() { ws_.async_read(buffer_, beast::bind_front_handler(&Socket::OnRead, shared_from_this())); }

  void OnRead(error_code ec, size_t) {
    if (ec) {  // closed or broken: no more frames; the connection ends when its handlers let go
      StopFrames();
      return;
    }
    const std::string text = beast::buffers_to_string(buffer_.data());
    buffer_.consume(buffer_.size());
    if (!ws_.got_text()) {
      SendError("expected a JSON text message, got " + std::to_string(text.size()) + " binary bytes");
    } else {
      try {
        const std::shared_ptr<const ViewState> state = params_->Apply(text);
        Queue({Text(StateJson(*state))});
        if (loop_) loop_->Submit(state);
      } catch (const std::exception& e) {  // refused: the state in force is unchanged
        SendError(e.what());
      }
    }
    Read();
  }

  static std::shared_ptr<const std::string> Text(const nlohmann::json& j) {
    return std::make_shared<const std::string>(
        j.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace));
  }

  void SendError(const std::string& message) {
    Queue({Text({{"type", "error"}, {"message", message}, {"seq", params_ ? params_->current()->seq : 0}})});
  }

  void SendFrame(const Frame& f) {
    Queue({Text(f.info)});
    Queue({std::make_shared<const std::string>(f.jpeg), true, true});
    if (!f.psf_png.empty()) {
      Queue({Text(f.psf_info)});
      Queue({std::make_shared<const std::string>(f.psf_png), true});
    }
  }

  void Queue(Out out) {
    if (closing_) return;
    if (queue_.size() >= kMaxQueued) {  // the peer does not read: let it go
      closing_ = true;
      error_code ignored;
      beast::get_lowest_layer(ws_).socket().close(ignored);
      return;
    }
    queue_.push_back(std::move(out));
    if (queue_.size() == 1) Write();
  }

  void Write() {
    const Out& out = queue_.front();
    ws_.binary(out.binary);
    ws_.async_write(net::buffer(*out.data), beast::bind_front_handler(&Socket::OnWrite, shared_from_this()));
  }

  void OnWrite(error_code ec, size_t) {
    if (ec) {  // closed mid-frame: stop writing; the read side ends the connection
      closing_ = true;
      queue_.clear();
      return;
    }
    const bool frame = queue_.front().frame;
    queue_.pop_front();
    if (frame && loop_) loop_->Delivered();
    if (!queue_.empty()) Write();
  }

  websocket::stream<beast::tcp_stream> ws_;
  std::shared_ptr<const Shared> shared_;
  beast::flat_buffer buffer_;
  std::optional<ViewParameters> params_;
  std::unique_ptr<FrameLoop> loop_;
  std::deque<Out> queue_;
  bool closing_ = false;
};

// One HTTP connection: the page, or the upgrade to the WebSocket.
class HttpSession : public std::enable_shared_from_this<HttpSession> {
 public:
  HttpSession(tcp::socket socket, std::shared_ptr<const Shared> shared,
              std::vector<std::weak_ptr<Socket>>& sockets)
      : stream_(std::move(socket)), shared_(std::move(shared)), sockets_(sockets) {}

  void Read() {
    parser_.emplace();
    parser_->body_limit(kMaxRequestBytes);
    stream_.expires_after(std::chrono::seconds(30));
    http::async_read(stream_, buffer_, *parser_,
                     beast::bind_front_handler(&HttpSession::OnRead, shared_from_this()));
  }

 private:
  void OnRead(error_code ec, size_t) {
    if (ec) return;  // end of stream, timeout, a bad request: close
    http::request<http::string_body> request = parser_->release();
    // A WebSocket is not bound by the same-origin policy and the page is on
    // the loopback: without these checks any site open in the browser could
    // watch and drive the viewer.
    if (const std::string why = Refusal(request, *shared_); !why.empty())
      return Respond(request, http::status::forbidden, "lgtsim view: refused: " + why + "\n");
    if (websocket::is_upgrade(request)) {
      if (PathOf(TargetOf(request)) != "/ws")
        return Respond(request, http::status::not_found, "lgtsim view: the WebSocket is /ws\n");
      if (shared_->clients >= shared_->max_clients)
        return Respond(request, http::status::service_unavailable,
                       "lgtsim view: refused: " + std::to_string(shared_->max_clients) +
                           " clients are connected, the most --max-clients allows; close one or restart "
                           "with a larger --max-clients\n");
      stream_.expires_never();
      auto socket = std::make_shared<Socket>(stream_.release_socket(), shared_);
      std::erase_if(sockets_, [](const std::weak_ptr<Socket>& w) { return w.expired(); });
      sockets_.push_back(socket);
      socket->Start(std::move(request));
      return;
    }
    const bool get = request.method() == http::verb::get || request.method() == http::verb::head;
    const std::string_view path = PathOf(TargetOf(request));
    if (!get) return Respond(request, http::status::method_not_allowed, "lgtsim view: GET only\n");
    if (path != "/" && path != "/index.html")
      return Respond(request, http::status::not_found, "lgtsim view: no such page (the viewer is at /)\n");
    Respond(request, http::status::ok, PageHtml());
  }

  // The page (200) or a plain-text refusal; a refused request closes the connection.
  void Respond(const http::request<http::string_body>& request, http::status status, std::string body) {
    auto response = std::make_shared<http::response<http::string_body>>();
    const bool ok = status == http::status::ok;
    response->result(status);
    response->version(request.version());
    response->keep_alive(ok && request.keep_alive());
    response->set(http::field::server, "lgtsim/" + std::string(Version()));
    response->set(http::field::content_type, ok ? "text/html; charset=utf-8" : "text/plain");
    response->set(http::field::cache_control, "no-store");
    if (request.method() != http::verb::head) response->body() = std::move(body);
    response->prepare_payload();
    http::async_write(stream_, *response, [self = shared_from_this(), response](error_code ec, size_t) {
      if (!ec && response->keep_alive()) return self->Read();
      error_code ignored;
      self->stream_.socket().shutdown(tcp::socket::shutdown_send, ignored);
    });
  }

  beast::tcp_stream stream_;
  std::shared_ptr<const Shared> shared_;
  std::vector<std::weak_ptr<Socket>>& sockets_;
  beast::flat_buffer buffer_;
  std::optional<http::request_parser<http::string_body>> parser_;
};

}  // namespace

struct ViewServer::Impl {
  FrameLoopReaper reaper;  // first in, last out: it outlives every connection
  net::io_context ioc{1};
  tcp::acceptor acceptor{ioc};
  net::signal_set signals{ioc, SIGINT, SIGTERM};
  std::shared_ptr<const Shared> shared;
  std::vector<std::weak_ptr<Socket>> sockets;

  void Accept() {
    acceptor.async_accept([this](error_code ec, tcp::socket socket) {
      if (!acceptor.is_open()) return;
      if (!ec) std::make_shared<HttpSession>(std::move(socket), shared, sockets)->Read();
      Accept();
    });
  }
};

ViewServer::ViewServer(std::shared_ptr<const RgbdScene> scene, const ServerOptions& o)
    : impl_(std::make_unique<Impl>()) {
  auto shared = std::make_shared<Shared>();
  shared->scene = scene;
  shared->initial = o.initial;
  shared->quality = o.jpeg_quality;
  shared->pipelined = o.pipelined;
  shared->reaper = &impl_->reaper;
  shared->token = o.token.empty() ? RandomToken() : o.token;
  Require(o.max_clients >= 1, "--max-clients must be at least 1, got " + std::to_string(o.max_clients));
  shared->max_clients = o.max_clients;
  const ViewParameters check(scene, o.initial);  // refuses bad initial parameters before binding
  shared->input_jpeg = std::make_shared<const std::string>(EncodeJpeg(scene->color, o.jpeg_quality));
  const nlohmann::json hello = {{"type", "hello"},
                                {"width", scene->width()},
                                {"height", scene->height()},
                                {"focal_px", scene->focal_px},
                                {"version", Version()},
                                {"ranges", ControlRanges()},
                                {"zernike", check.zernike_choices()}};
  shared->hello = std::make_shared<const std::string>(hello.dump());

  error_code ec;
  const net::ip::address address = net::ip::make_address(o.host, ec);
  Require(!ec, "--host '" + o.host +
                   "' is not an IP address (for example 127.0.0.1, or 0.0.0.0 for every interface)");
  Require(o.port >= 0 && o.port <= 65535, "--port must be 0..65535, got " + std::to_string(o.port));
  const tcp::endpoint endpoint(address, static_cast<unsigned short>(o.port));
  const std::string where = o.host + ":" + std::to_string(o.port);
  impl_->acceptor.open(endpoint.protocol(), ec);
  Require(!ec, "cannot open a socket for " + where + ": " + ec.message());
  impl_->acceptor.set_option(net::socket_base::reuse_address(true), ec);
  impl_->acceptor.bind(endpoint, ec);
  Require(!ec, "cannot listen on " + where + ": " + ec.message() +
                   (o.port != 0 ? " (--port 0 picks a free port)" : ""));
  impl_->acceptor.listen(net::socket_base::max_listen_connections, ec);
  Require(!ec, "cannot listen on " + where + ": " + ec.message());
  shared->bound = address;
  shared->port = impl_->acceptor.local_endpoint().port();
  impl_->shared = shared;
}

ViewServer::~ViewServer() {
  // The render threads end while the io_context they post to still exists.
  for (const std::weak_ptr<Socket>& w : impl_->sockets)
    if (const auto s = w.lock()) s->StopFrames();
  impl_->reaper.Drain();
}

int ViewServer::port() const { return impl_->shared->port; }

const std::string& ViewServer::token() const { return impl_->shared->token; }

std::string ViewServer::url() const {
  const std::string host = impl_->shared->bound.to_string();
  return "http://" + (impl_->shared->bound.is_v6() ? "[" + host + "]" : host) + ":" + std::to_string(port()) +
         "/?token=" + token();
}

void ViewServer::Run() {
  impl_->signals.async_wait([this](error_code ec, int) {
    if (!ec) Stop();
  });
  impl_->Accept();
  impl_->ioc.run();
}

void ViewServer::Stop() {
  net::post(impl_->ioc, [this] {
    error_code ignored;
    impl_->acceptor.close(ignored);
    impl_->signals.cancel(ignored);
    for (const std::weak_ptr<Socket>& w : impl_->sockets)
      if (const auto s = w.lock()) s->StopFrames();
    impl_->ioc.stop();
  });
}

}  // namespace lgtsim::viewer
