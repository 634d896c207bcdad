// The `lgtsim view` server: HTTP and WebSocket on one port with Boost.Beast
// (asynchronous, one network thread). GET / serves the page (app/viewer/
// index.html, compiled into the executable); /ws is the WebSocket. Each
// connection has its own ViewParameters and FrameLoop (view_session.h): the
// network thread parses and applies messages, the loop's render thread
// renders the newest state and the network thread writes its frames.
//
// Messages to the page are JSON text, each binary message announced by the
// text message before it: {"type": "hello"} (scene size, control ranges, the
// "zernike" choices),
// {"type": "input"} + the sharp input (JPEG), {"type": "state"} after every
// accepted message, {"type": "error", "message"} for a refused one (nothing
// changed), {"type": "frame"} (timings) + the frame (JPEG), {"type": "psf"} +
// the PSF at the focus distance (PNG).
//
// Only the page this server served may drive it: every request must carry
// the per-run random token (the printed URL's ?token=, which the page passes
// on to /ws), name the bound address in Host (a DNS-rebinding page names its
// own domain) and, when it has one, an Origin equal to that address; anything
// else is answered 403 before any upgrade. Beyond --max-clients open
// WebSockets the upgrade is answered 503.
#pragma once
#include <map>
#include <memory>
#include <string>

#include "core/scene.h"

namespace lgtsim::viewer {

struct ServerOptions {
  std::string host = "127.0.0.1";  // an IP address
  int port = 0;                    // 0: any free port
  int jpeg_quality = 95;
  bool pipelined = true;  // encode a frame while the next renders (false: in turn, for comparison)
  std::map<std::string, std::string> initial;  // starting parameters (view_session.h's keys)
  std::string token;                           // the access token; empty: a fresh random one (128 bits)
  int max_clients = 8;                         // open WebSockets at most; one more is refused (503)
};

class ViewServer {
 public:
  // Checks the initial parameters and binds the port; throws lgtsim::Error
  // naming the host, the port or the parameter at fault.
  ViewServer(std::shared_ptr<const RgbdScene> scene, const ServerOptions& options);
  ~ViewServer();
  int port() const;
  const std::string& token() const;
  // The page's address with the token: http://HOST:PORT/?token=TOKEN.
  std::string url() const;
  // Serves until Stop() (from any thread) or SIGINT / SIGTERM.
  void Run();
  void Stop();

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

// The page (app/viewer/index.html) as compiled in.
const std::string& PageHtml();

}  // namespace lgtsim::viewer
