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
#include <vector>

#include "core/eye.h"
#include "core/planes.h"
#include "core/pupil.h"
#include "core/scene.h"
#include "lgt/footprint_gather.h"
#include "lgt/light_gathering_tree.h"

namespace lgtsim {

enum class GatherModel { kFootprint, kTree };

struct RenderSettings {
  GatherModel model = GatherModel::kFootprint;
  int planes = 14;         // NP
  int rays = 314;          // tree: requested NR; the closest pupil grid is used (314 -> 317)
  int lattice_radius = 0;  // footprint: pupil lattice radius n; 0 = ChooseLattice for the scene's largest blur
  BorderRule border = BorderRule::kClamp;  // footprint gather (the tree clamps)
  bool mix_encoded = false;
  cv::Rect window;         // empty = whole image
};

struct RenderResult {
  cv::Mat image;           // CV_32FC3 linear, the window's size
  cv::Mat plane_index;     // CV_8UC1, full image
  LightGatheringTree tree;      // kTree
  FootprintRays footprints;     // kFootprint
  int ray_count = 0;            // rays (tree) or pupil cells (footprint) used
  int border_band_px = 0;       // pixels within this distance of the border depend on the border rule
  std::vector<double> plane_diopters;
  double build_ms = 0, gather_ms = 0;
};

RenderResult Render(const RgbdScene& scene, const Eye& eye, const RenderSettings& settings);
// The paper's setting: the tree, 14 planes, 317 rays.
inline RenderSettings TreeSettings() {
  RenderSettings s;
  s.model = GatherModel::kTree;
  return s;
}

// The largest blur diameter (pixels) over the planes, either meridian: f_px A |D_k - P|.
double MaxBlurPx(const Eye& eye, const DepthPlanes& planes, double focal_px);
const char* Name(GatherModel model);

}  // namespace lgtsim
