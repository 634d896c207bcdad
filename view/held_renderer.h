// One scene held for many renders: the renderer under every front end
// (`lgtsim render` and batch, a render each; `animate` and Python's Renderer,
// a frame per eye; the viewer, a frame per message). It keeps the scene as
// loaded, the scene seen through the last worn lens (core/worn_lens.h), and
// lgt/render.h's Renderer over the scene the eye sees (its plane stack and
// pyramid kept, its rays rebuilt when the eye changes), and adds what a
// render adds to the gather: LCA (a ray set per channel), diffraction (the
// Airy pattern per channel) and the border rule's crop. Whatever came before,
// Render gives the image of a one-off render bit for bit. One Render at a time.
#pragma once
#include <opencv2/core.hpp>

#include <memory>
#include <optional>

#include "core/eye.h"
#include "core/scene.h"
#include "core/spectacle_lens.h"
#include "lgt/render.h"
#include "view/cost_budget.h"

namespace lgtsim {

// What a render adds to the eye and the gather's settings.
struct RenderExtras {
  bool lca = false;          // --lca: each channel rendered with its own defocus
  bool diffraction = false;  // --diffraction: each channel convolved with its Airy pattern
  bool crop_border = false;  // --border crop: only the pixels the border rule does not reach
  Budget budget;             // the Airy kernels' (the gather's is checked with the settings)
};

// The part of the rendered window whose pixels do not depend on the border
// rule (--border crop): at least border_band_px from every image edge.
cv::Mat InteriorOf(const RenderResult& r, cv::Rect window, cv::Size image);

class HeldRenderer {
 public:
  // `keep_tree`: last() keeps the tree (a one-off render whose --stats count
  // its nodes); else it is dropped, the held Renderer having its own.
  explicit HeldRenderer(std::shared_ptr<const RgbdScene> scene, bool keep_tree = false);
  explicit HeldRenderer(RgbdScene scene)
      : HeldRenderer(std::make_shared<const RgbdScene>(std::move(scene))) {}

  // The scene the eye sees: the held one, or the one seen through `lens`
  // (made on first use and kept while the lens stays the same). Resolve the
  // render settings against it (--planes auto reads its depth).
  std::shared_ptr<const RgbdScene> SceneFor(const std::optional<TrialLens>& lens);

  // The image as `lgtsim render` writes it: the window, or its interior with
  // crop_border. Throws lgtsim::Error before any work when the Airy kernels
  // exceed extras.budget. The gather's parallel loops run in the caller's
  // TBB context, so a task_group_context around the call cancels them.
  cv::Mat Render(const Eye& eye, const std::optional<TrialLens>& lens, const RenderSettings& settings,
                 const RenderExtras& extras);

  const RgbdScene& scene() const { return *input_; }
  const RenderResult& last() const { return last_; }  // the last render (its window)
  const RenderSettings& settings() const { return settings_; }
  int ray_builds() const { return ray_builds_before_ + (renderer_ ? renderer_->ray_builds() : 0); }

 private:
  std::shared_ptr<const RgbdScene> input_, seen_;  // seen_: through seen_lens_ when it is set
  std::optional<TrialLens> seen_lens_;
  std::optional<Renderer> renderer_;  // over *renderer_scene_
  std::shared_ptr<const RgbdScene> renderer_scene_;
  int ray_builds_before_ = 0;  // by renderers over earlier scenes
  bool keep_tree_ = false;
  RenderSettings settings_;
  RenderResult last_;
};

}  // namespace lgtsim
