#include "lgt/render.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>

#include "core/error.h"
#include "core/image.h"
#include "core/timer.h"
#include "core/zernike.h"

namespace lgtsim {

double MaxBlurPx(const Eye& eye, const DepthPlanes& planes, double focal_px) {
  double m = 0;
  for (double D : planes.all_diopters()) m = std::max(m, 2 * MaxRayOffsetPx(eye, D, focal_px));
  return m;
}

FootprintRays FootprintRaysFor(const Eye& eye, const DepthPlanes& planes, double focal_px, int lattice_radius,
                               double plane_merge_px) {
  const int n = lattice_radius > 0 ? lattice_radius
                : eye.higher_order && HasOrderAboveTwo(*eye.higher_order)
                    ? kHigherOrderLattice
                    : ChooseLattice(MaxBlurPx(eye, planes, focal_px));
  return MakeFootprintRays(eye, n, planes, focal_px, plane_merge_px);
}

std::vector<double> PlaneMergeTolerances(const FootprintRays& rays) {
  if (rays.ray_count() == 0) return {};
  return rays.merge_tolerance;
}

const char* Name(GatherModel model) { return model == GatherModel::kTree ? "tree" : "footprint"; }

namespace {

const RenderSettings& Validated(const RenderSettings& s) {
  Require(s.planes >= 1, "the depth plane count must be >= 1, got " + std::to_string(s.planes));
  Require(s.rays >= 1, "the pupil ray count must be >= 1, got " + std::to_string(s.rays));
  return s;
}

// The pad a pyramid of `levels` levels is built with for rays needing `need`
// px: a multiple of the coarsest texel 2^levels, so texels sit at the same
// image coordinates whatever the pad, and a texel more than needed, so no
// pixel reads the last, partial texel that HalveBox completes by repetition.
int AlignedPad(int need, int levels) {
  if (levels == 0) return need;
  const int texel = 1 << levels;
  return (need + texel + texel - 1) / texel * texel;
}

}  // namespace

Renderer::Renderer(RgbdScene scene, RenderSettings settings)
    : scene_(std::move(scene)),
      settings_(Validated(settings)),
      stack_(MakePlaneStack(scene_, settings.planes)) {
  source_ = settings_.mix_encoded ? LinearToSrgb(scene_.color) : scene_.color;
}

void Renderer::SetSettings(const RenderSettings& s) {
  Validated(s);
  const RenderSettings old = settings_;
  if (s.planes != old.planes) {
    stack_ = MakePlaneStack(scene_, s.planes);
    pyramid_.reset();
  }
  if (s.model != old.model || s.planes != old.planes || s.rays != old.rays ||
      s.lattice_radius != old.lattice_radius || s.plane_merge_px != old.plane_merge_px)
    rays_eye_.reset();
  if (s.mix_encoded != old.mix_encoded) {
    source_ = s.mix_encoded ? LinearToSrgb(scene_.color) : scene_.color;
    pyramid_.reset();
  }
  if (s.border != old.border) pyramid_.reset();
  settings_ = s;
}

bool Renderer::BuildRays(const Eye& eye) {
  if (rays_eye_ && *rays_eye_ == eye) return false;
  rays_eye_.reset();  // until the build below succeeds
  const RenderSettings& s = settings_;
  if (s.model == GatherModel::kTree) {
    tree_ = BuildTree(eye, MakePupilGrid(s.rays), stack_.planes, scene_.focal_px);
    packed_ = PackTree(tree_, scene_.width());
  } else {
    footprints_ = FootprintRaysFor(eye, stack_.planes, scene_.focal_px, s.lattice_radius, s.plane_merge_px);
  }
  rays_eye_ = eye;
  ++ray_builds_;
  return true;
}

bool Renderer::EnsurePyramid() {
  const int need = FootprintPad(footprints_), levels = footprints_.max_level();
  const PyramidPlanes wanted = PyramidPlanesFor(footprints_);
  if (pyramid_ && pyramid_->levels() >= levels && pyramid_->pad() >= AlignedPad(need, levels) &&
      pyramid_->Covers(wanted))
    return false;
  const int grown_levels = pyramid_ ? std::max(levels, pyramid_->levels()) : levels;
  const int grown_need = pyramid_ ? std::max(need, pyramid_->pad()) : need;
  // The pyramid holds the planes these rays' groups read and those it held
  // (a level is the padded image's size for each plane, so not all of them).
  PyramidPlanes grown(grown_levels, std::vector<bool>(std::max(0, stack_.count() - 1), false));
  auto add = [&](const PyramidPlanes& p) {
    for (size_t L = 0; L < p.size(); ++L)
      for (size_t k = 0; k < p[L].size(); ++k) grown[L][k] = grown[L][k] || p[L][k];
  };
  add(wanted);
  if (pyramid_) add(pyramid_->built());
  pyramid_.reset();  // free the old one before building the larger
  pyramid_.emplace(source_, stack_, grown_levels, AlignedPad(grown_need, grown_levels), settings_.border,
                   grown);
  ++pyramid_builds_;
  return true;
}

RenderResult Renderer::Render(const Eye& eye) {
  ValidateEye(eye);
  const RenderSettings& s = settings_;
  RenderResult r;
  r.plane_diopters = stack_.planes.all_diopters();
  r.plane_index = stack_.index;
  const auto t0 = std::chrono::steady_clock::now();
  bool built = BuildRays(eye);
  if (s.model == GatherModel::kFootprint) built = EnsurePyramid() || built;
  r.build_ms = built ? MsSince(t0) : 0;
  const auto t1 = std::chrono::steady_clock::now();
  if (s.model == GatherModel::kTree) {
    r.tree = tree_;
    r.ray_count = tree_.ray_count;
    r.border_band_px = std::max(tree_.MaxOffsetX(), tree_.MaxOffsetY());
    r.image = Gather(packed_, source_, stack_, s.window);
  } else {
    r.footprints = footprints_;
    r.ray_count = footprints_.ray_count();
    r.border_band_px = footprints_.reach_px();
    r.image = GatherFootprints(footprints_, source_, stack_, *pyramid_, s.window);
  }
  r.gather_ms = MsSince(t1);
  if (s.mix_encoded) r.image = SrgbToLinear(r.image);
  return r;
}

RenderResult Render(const RgbdScene& scene, const Eye& eye, const RenderSettings& settings) {
  ValidateEye(eye);  // the eye's error first, as before the plane stack is built
  return Renderer(scene, settings).Render(eye);
}

}  // namespace lgtsim
