#include "view/held_renderer.h"

#include "core/error.h"
#include "core/worn_lens.h"
#include "lgt/diffraction.h"
#include "view/lca_render.h"

namespace lgtsim {

namespace {

bool SameLens(const TrialLens& a, const TrialLens& b) {
  return a.sphere_D == b.sphere_D && a.cylinder_D == b.cylinder_D && a.axis_deg == b.axis_deg &&
         a.vertex_m == b.vertex_m && a.transmission == b.transmission;
}

}  // namespace

cv::Mat InteriorOf(const RenderResult& r, cv::Rect window, cv::Size image) {
  if (window.empty()) window = {0, 0, image.width, image.height};
  const int b = r.border_band_px;
  const cv::Rect inner = cv::Rect(b, b, image.width - 2 * b, image.height - 2 * b) & window;
  Require(inner.area() > 0, "--border crop: every pixel depends on the border rule (the blur reaches " +
                                std::to_string(b) + " px)");
  return r.image(inner - window.tl()).clone();
}

HeldRenderer::HeldRenderer(std::shared_ptr<const RgbdScene> scene, bool keep_tree)
    : input_(std::move(scene)), keep_tree_(keep_tree) {
  Require(input_ != nullptr, "HeldRenderer: no scene");
}

std::shared_ptr<const RgbdScene> HeldRenderer::SceneFor(const std::optional<TrialLens>& lens) {
  if (!lens) return input_;
  if (!seen_lens_ || !SameLens(*seen_lens_, *lens)) {
    seen_.reset();  // the old one's memory first
    seen_ = std::make_shared<const RgbdScene>(SceneThroughLens(*input_, *lens));
    seen_lens_ = *lens;
  }
  return seen_;
}

cv::Mat HeldRenderer::Render(const Eye& eye, const std::optional<TrialLens>& lens,
                             const RenderSettings& settings, const RenderExtras& extras) {
  const std::shared_ptr<const RgbdScene> s = SceneFor(lens);
  if (extras.diffraction)
    RequireWithinBudget("render", EstimateAiry(eye.pupil_mm, s->focal_px), extras.budget,
                        "leave out --diffraction at this focal length");
  settings_ = settings;
  if (renderer_scene_ != s) {  // another scene (a lens changed): another plane stack
    ray_builds_before_ += renderer_ ? renderer_->ray_builds() : 0;
    renderer_.reset();
    renderer_.emplace(*s, settings_);
    renderer_scene_ = s;
  } else {
    renderer_->SetSettings(settings_);
  }
  // The held plane stack and pyramid; the rays only when the eye changed
  // (with LCA, each channel's eye in turn).
  last_ = extras.lca ? RenderWithLca(eye, [this](const Eye& e) { return renderer_->Render(e); })
                     : renderer_->Render(eye);
  if (extras.diffraction)  // each channel at its primary's wavelength (core/chromatic_eye.h)
    last_.image = WithDiffraction(last_.image, eye.pupil_mm, s->focal_px, ChannelWavelengthsNm());
  if (!keep_tree_) last_.tree = {};
  if (extras.crop_border) return InteriorOf(last_, settings_.window, s->color.size());
  return last_.image;
}

}  // namespace lgtsim
