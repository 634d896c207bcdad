// One `lgtsim render` as a value: its options (scene, eye, model, outputs),
// how it runs (RunRender, with scenes shared through a SceneCache) and how
// its outputs are written (WriteRenderOutputs: image, plane map, sidecar
// JSON). The render command and the batch (app/batch.h) both run renders
// through these, so a batch job is exactly the render command with the same
// flags; the Python package binds the same functions. Held renders (animate,
// Python's Renderer, the viewer) go through view/held_renderer.h too.
#pragma once
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "app/cli_options.h"
#include "view/held_renderer.h"

namespace lgtsim::cli {

struct RenderJob {
  SceneArgs scene;
  EyeArgs eye;
  RenderArgs model;
  std::string output, save_planes, from_sidecar;
  bool lca = false, diffraction = false, no_sidecar = false;
};

// What a rendered view is made of, the flags render and animate share: the
// scene, eye, model and gather options, --lca and --diffraction.
void AddRenderedViewOptions(CLI::App* app, SceneArgs& scene, EyeArgs& eye, RenderArgs& model, bool& lca,
                            bool& diffraction);

// Every render flag (AddRenderedViewOptions', -o, --save-planes,
// --from-sidecar, --no-sidecar) bound to `job`.
void AddRenderJobOptions(CLI::App* app, RenderJob& job);

// The job's input files as (flag, path): --scene, --color, --depth, --calib, --zernike.
std::vector<std::pair<std::string, std::string>> RenderInputs(const RenderJob& job);

// Refuses, before any work, outputs that cannot be written (extension,
// folder) or that name an input or each other (the sidecar included).
void CheckRenderOutputs(const RenderJob& job);

// Loaded scenes by their scene options: a batch loads each scene once.
class SceneCache {
 public:
  // The scene for `args` (loaded on first use); `load_ms` receives the time
  // spent loading it now (0 when it was cached), `notes` what loading found.
  std::shared_ptr<const RgbdScene> Get(const SceneArgs& args, double* load_ms = nullptr,
                                       SceneNotes* notes = nullptr);
  int loads() const { return loads_; }
  int hits() const { return hits_; }

 private:
  std::mutex mutex_;
  std::map<std::string, std::pair<std::shared_ptr<const RgbdScene>, SceneNotes>> scenes_;
  int loads_ = 0, hits_ = 0;
};

struct RenderOutcome {
  cv::Mat image;  // what is written: the window, or its interior with --border crop
  RenderResult result;
  RenderSettings settings;
  Eye eye;
  EyeNotes notes;
  cv::Size scene_size;
  double focal_px = 0;
  int filled_pixels = 0;
  SceneNotes scene_notes;  // the scale and shift fitted through --depth-anchor, the scene's warnings
  double load_ms = 0, render_ms = 0;
};

// Builds the eye, takes the scene from the cache, renders (view/held_renderer.h:
// the renderer under every front end, here for one render).
RenderOutcome RunRender(const RenderJob& job, SceneCache& cache);

// Writes the image (and --save-planes), each output with its sidecar JSON:
// `command` is CommandJson of the parsed options; timings are added here.
void WriteRenderOutputs(const RenderJob& job, const RenderOutcome& outcome, const nlohmann::json& command);

}  // namespace lgtsim::cli
