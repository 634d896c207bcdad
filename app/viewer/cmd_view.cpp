// lgtsim view: an interactive viewer of a scene in the browser (app/viewer/:
// view_server.h serves index.html and streams frames over a WebSocket).
#include <cstdio>
#include <memory>

#include "app/cli_options.h"
#include "app/commands.h"
#include "app/lca_render.h"
#include "app/messages.h"
#include "app/viewer/view_server.h"
#include "core/error.h"

namespace lgtsim::cli {

namespace {

struct ViewCommand {
  SceneArgs scene;
  std::string host = "127.0.0.1", gather = "tree", pipeline = "on", zernike;
  bool lca = false, diffraction = false;
  int port = 8765, quality = 95, threads = 0, max_clients = 8;

  void Run() const {
    const ThreadLimit limit(threads);
    viewer::ServerOptions o;
    o.host = host;
    o.port = port;
    o.jpeg_quality = quality;
    o.pipelined = pipeline == "on";
    o.max_clients = max_clients;
    o.initial = {{"gather", gather}};
    if (lca) o.initial["lca"] = "true";
    if (diffraction) o.initial["diffraction"] = "true";
    if (!zernike.empty()) o.initial["zernike"] = zernike;
    const auto loaded = std::make_shared<const RgbdScene>(LoadScene(scene));
    viewer::ViewServer server(loaded, o);
    // The URL alone on stdout (scripts and tests read it), the rest on stderr.
    std::printf("%s\n", server.url().c_str());
    std::fflush(stdout);
    Info("lgtsim: view: %dx%d scene, %s gather; open the URL above in a browser; Ctrl-C stops the server\n",
         loaded->width(), loaded->height(), gather.c_str());
    // Each message resolves an eye as `render` does; its information lines
    // and warnings would repeat per slider step: the page shows the warnings.
    SetQuiet(true);
    SetWarningsOnStderr(false);
    server.Run();
  }
};

}  // namespace

void AddViewCommand(CLI::App& app) {
  auto cmd = std::make_shared<ViewCommand>();
  CLI::App* sub = app.add_subcommand(
      "view",
      "Serve an interactive viewer of the scene on a local web page: sliders for the eye and the worn "
      "correction, "
      "click to focus, split view, zoom, the PSF at the focus distance, live frame timing. Prints the URL.");
  AddSceneOptions(sub, cmd->scene);
  sub->add_option("--host", cmd->host, "IP address to listen on (0.0.0.0: every interface)")
      ->capture_default_str();
  sub->add_option("--port", cmd->port, "TCP port; 0 picks a free one")
      ->check(WholeInRange(0, 65535))
      ->capture_default_str();
  sub->add_option(
         "--gather", cmd->gather,
         "the method the page starts with: tree (the paper's, tens of ms a frame at 741x500: interactive) "
         "or footprint (render's default, some 0.5 s a frame); the page switches")
      ->check(CLI::IsMember({"footprint", "tree"}))
      ->capture_default_str();
  sub->add_option("--quality", cmd->quality, "JPEG quality of the frames (4:4:4 chroma)")
      ->check(WholeInRange(1, 100))
      ->capture_default_str();
  sub->add_option("--pipeline", cmd->pipeline,
                  "on: encode each frame while the next one renders; off: render and encode in turn (to "
                  "measure what the pipeline gains)")
      ->check(CLI::IsMember({"on", "off"}))
      ->capture_default_str();
  sub->add_option("--max-clients", cmd->max_clients,
                  "open pages (WebSockets) at most; one more is refused (HTTP 503) until one closes")
      ->check(WholeInRange(1, 256))
      ->capture_default_str();
  AddLcaOption(sub, cmd->lca);
  AddDiffractionOption(sub, cmd->diffraction);
  sub->add_option("--zernike", cmd->zernike,
                  "the eye's higher orders the page starts with: a preset (young, keratoconus) or a file "
                  "('pupil_mm D', then 'j c_um' lines); the page chooses among the presets and this file")
      ->group("Eye");
  AddThreadsOption(sub, cmd->threads);
  sub->callback([cmd] { cmd->Run(); });
}

}  // namespace lgtsim::cli
