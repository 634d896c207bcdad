#include "app/viewer/view_server.h"

#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/signal_set.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>

#include <chrono>
#include <csignal>
#include <deque>
#include <optional>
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
};

// One WebSocket connection: its parameters, its render thread, its writes.
class Socket : public std::enable_shared_from_this<Socket> {
 public:
  Socket(tcp::socket socket, std::shared_ptr<const Shared> shared)
      : ws_(std::move(socket)), shared_(std::move(shared)) {}
  ~Socket() { StopFrames(); }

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
    if (websocket::is_upgrade(request)) {
      // Only the page this server served may connect: a WebSocket is not
      // bound by the same-origin policy, so another site open in the
      // browser could otherwise drive the viewer.
      const std::string origin(request[http::field::origin]), host(request[http::field::host]);
      if (request.target() != "/ws" || (!origin.empty() && origin != "http://" + host)) return;
      stream_.expires_never();
      auto socket = std::make_shared<Socket>(stream_.release_socket(), shared_);
      std::erase_if(sockets_, [](const std::weak_ptr<Socket>& w) { return w.expired(); });
      sockets_.push_back(socket);
      socket->Start(std::move(request));
      return;
    }
    Respond(request);
  }

  void Respond(const http::request<http::string_body>& request) {
    auto response = std::make_shared<http::response<http::string_body>>();
    response->version(request.version());
    response->keep_alive(request.keep_alive());
    response->set(http::field::server, "lgtsim/" + std::string(Version()));
    const bool get = request.method() == http::verb::get || request.method() == http::verb::head;
    const bool page = request.target() == "/" || request.target() == "/index.html";
    if (get && page) {
      response->result(http::status::ok);
      response->set(http::field::content_type, "text/html; charset=utf-8");
      response->set(http::field::cache_control, "no-store");
      if (request.method() == http::verb::get) response->body() = PageHtml();
    } else {
      response->result(get ? http::status::not_found : http::status::method_not_allowed);
      response->set(http::field::content_type, "text/plain");
      response->body() = get ? "lgtsim view: no such page (the viewer is at /)\n" : "lgtsim view: GET only\n";
    }
    response->prepare_payload();
    http::async_write(stream_, *response, [self = shared_from_this(), response](error_code ec, size_t) {
      if (!ec && response->keep_alive()) self->Read();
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
  ViewParameters check(scene, o.initial);  // refuses bad initial parameters before binding
  (void)check;
  shared->input_jpeg = std::make_shared<const std::string>(EncodeJpeg(scene->color, o.jpeg_quality));
  const nlohmann::json hello = {{"type", "hello"},           {"width", scene->width()},
                                {"height", scene->height()}, {"focal_px", scene->focal_px},
                                {"version", Version()},      {"ranges", ControlRanges()}};
  shared->hello = std::make_shared<const std::string>(hello.dump());
  impl_->shared = shared;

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
}

ViewServer::~ViewServer() {
  // The render threads end while the io_context they post to still exists.
  for (const std::weak_ptr<Socket>& w : impl_->sockets)
    if (const auto s = w.lock()) s->StopFrames();
  impl_->reaper.Drain();
}

int ViewServer::port() const { return impl_->acceptor.local_endpoint().port(); }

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
