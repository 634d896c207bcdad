// One simulated view: the scene's depth planes, the rays for the eye, and the
// gather, with the timings and counts `lgtsim render --stats` prints. This is
// the entry point the CLI, the benchmarks and the reports share, so they all
// render the same way. The default gather is the footprint gather
// (lgt/footprint_gather.h: clean at any blur, bounded cost); `kTree` is the
// paper's light-gathering tree, equal to `trace --sampling grid`. Colours are mixed in linear light unless
// `mix_encoded` (the paper's literal, sRGB-encoded mixing): then the gather
// runs on encoded values and the result is decoded back to linear.
#pragma once
#include <opencv2/core.hpp>
#include <optional>
#include <vector>

#include "core/eye.h"
#include "core/planes.h"
#include "core/pupil.h"
#include "core/scene.h"
#include "lgt/footprint_gather.h"
#include "lgt/light_gathering_tree.h"
#include "lgt/packed_tree.h"

namespace lgtsim {

enum class GatherModel { kFootprint, kTree };

struct RenderSettings : PlaneModelSettings {
  GatherModel model = GatherModel::kFootprint;
  // footprint: pupil lattice radius n; 0 = ChooseLattice for the scene's largest blur
  int lattice_radius = 0;
  // footprint: plane groups' tolerance (0 = every plane its own group)
  double plane_merge_px = kPlaneMergePx;
  BorderRule border = BorderRule::kClamp;  // footprint gather (the tree clamps)
};

struct RenderResult {
  cv::Mat image;             // CV_32FC3 linear, the window's size
  cv::Mat plane_index;       // CV_8UC1, full image
  LightGatheringTree tree;   // kTree
  FootprintRays footprints;  // kFootprint
  int ray_count = 0;         // rays (tree) or pupil cells (footprint) used
  int border_band_px = 0;    // pixels within this distance of the border depend on the border rule
  std::vector<double> plane_diopters;
  double build_ms = 0, gather_ms = 0;
};

// One render: Renderer(scene, settings).Render(eye), the same image bit for bit.
RenderResult Render(const RgbdScene& scene, const Eye& eye, const RenderSettings& settings);

// A scene kept ready for many renders (a live viewer, the Python bindings, a
// sweep over eyes). It holds the scene, its PlaneStack (rebuilt only when
// the plane count changes) and, for the footprint gather, the eye-independent
// PlanePyramid (built on first use, rebuilt larger only when an eye needs
// more levels or a wider pad, or when the border rule or the colour mixing
// changes). The rays, or the tree and its packing, are rebuilt only when the
// eye or a setting they depend on (model, planes, rays, lattice_radius, plane_merge_px)
// changed since the last Render; a window change needs nothing rebuilt. The pyramid's pad is a
// multiple of its coarsest texel, with a texel to spare, so a grown pyramid
// gives every pixel the same texels as a fresh one: Render(eye) equals
// lgtsim::Render(scene(), eye, settings()) bit for bit whatever came before.
// One Render at a time per Renderer.
class Renderer {
 public:
  explicit Renderer(RgbdScene scene, RenderSettings settings = {});
  RenderResult Render(const Eye& eye);
  void SetSettings(const RenderSettings& settings);

  const RgbdScene& scene() const { return scene_; }
  const RenderSettings& settings() const { return settings_; }
  const PlaneStack& stack() const { return stack_; }
  // How many times the rays (or the tree) and the pyramid have been built.
  int ray_builds() const { return ray_builds_; }
  int pyramid_builds() const { return pyramid_builds_; }

 private:
  bool BuildRays(const Eye& eye);  // false when the last eye's rays still hold
  bool EnsurePyramid();            // false when the pyramid already suffices

  RgbdScene scene_;
  RenderSettings settings_;
  PlaneStack stack_;
  cv::Mat source_;               // the colour the gathers read: linear, or encoded when mix_encoded
  std::optional<Eye> rays_eye_;  // the eye tree_ / footprints_ were built for; empty: none valid
  LightGatheringTree tree_;
  PackedTree packed_;  // tree_, packed once for the scene's width
  FootprintRays footprints_;
  std::optional<PlanePyramid> pyramid_;
  int ray_builds_ = 0, pyramid_builds_ = 0;
};

// The paper's setting: the tree, 14 planes, 317 rays.
inline RenderSettings TreeSettings() {
  RenderSettings s;
  s.model = GatherModel::kTree;
  return s;
}

// The largest blur diameter (pixels) over the planes, either meridian: f_px A |D_k - P|.
double MaxBlurPx(const Eye& eye, const DepthPlanes& planes, double focal_px);
// The footprint gather's rays for an eye as Render builds them: the lattice
// `lattice_radius`, or (0) the higher-order lattice or ChooseLattice.
FootprintRays FootprintRaysFor(const Eye& eye, const DepthPlanes& planes, double focal_px, int lattice_radius,
                               double plane_merge_px);
// The tolerance of each plane's groups (FootprintRays::merge_tolerance), for
// TraceSettings::plane_merge_px; empty when merge_px is 0.
std::vector<double> PlaneMergeTolerances(const FootprintRays& rays);
const char* Name(GatherModel model);

}  // namespace lgtsim
