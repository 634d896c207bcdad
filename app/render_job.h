// One `lgtsim render` as a value: its options (scene, eye, model, outputs),
// how it runs (RunRender, with scenes shared through a SceneCache) and how
// its outputs are written (WriteRenderOutputs: image, plane map, sidecar
// JSON). The render command and the batch (app/batch.h) both run renders
// through these, so a batch job is exactly the render command with the same
// flags; the Python package binds the same functions.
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

// Builds the eye, takes the scene from the cache, renders.
// The part of the rendered window whose pixels do not depend on the border
// rule (--border crop): at least border_band_px from every image edge.
cv::Mat InteriorOf(const RenderResult& r, cv::Rect window, cv::Size image);
RenderOutcome RunRender(const RenderJob& job, SceneCache& cache);

// One scene rendered for many eyes, each exactly as RunRender renders it (the
// same image bit for bit): through lgt/render.h's Renderer, which keeps the
// plane stack and pyramid and rebuilds the rays only when the eye changes. An
// eye wearing a lens (another scene per lens) or --lca (one per channel) gets
// a one-off render. The Python package's Renderer and `lgtsim animate`
// render through it. One Render at a time.
class HeldSceneRenderer {
 public:
  HeldSceneRenderer(RgbdScene scene, RenderArgs args);
  // The image as `render` writes it (the window, or its interior with --border crop).
  cv::Mat Render(const Eye& eye, const EyeNotes& notes, bool lca, bool diffraction);
  const RgbdScene& scene() const { return scene_; }
  const RenderResult& last() const { return last_; }  // the last render, without the tree
  const RenderSettings& settings() const { return settings_; }
  int ray_builds() const { return renderer_ ? renderer_->ray_builds() : 0; }

 private:
  RgbdScene scene_;
  RenderArgs args_;
  std::optional<Renderer> renderer_;  // over scene_, made on the first render that can use it
  RenderSettings settings_;
  RenderResult last_;
};

// Writes the image (and --save-planes), each output with its sidecar JSON:
// `command` is CommandJson of the parsed options; timings are added here.
void WriteRenderOutputs(const RenderJob& job, const RenderOutcome& outcome, const nlohmann::json& command);

}  // namespace lgtsim::cli
