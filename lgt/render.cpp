#include "lgt/render.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>

#include "core/error.h"
#include "core/image.h"
#include "core/timer.h"

namespace lgtsim {

double MaxBlurPx(const Eye& eye, const DepthPlanes& planes, double focal_px) {
  double m = 0;
  for (double D : planes.all_diopters()) m = std::max(m, 2 * MaxRayOffsetPx(eye, D, focal_px));
  return m;
}

const char* Name(GatherModel model) { return model == GatherModel::kTree ? "tree" : "footprint"; }

RenderResult Render(const RgbdScene& scene, const Eye& eye, const RenderSettings& s) {
  ValidateEye(eye);
  Require(s.planes >= 1, "the depth plane count must be >= 1, got " + std::to_string(s.planes));
  Require(s.rays >= 1, "the pupil ray count must be >= 1, got " + std::to_string(s.rays));
  RenderResult r;
  const DepthPlanes planes = DepthPlanes::ForDepth(scene.depth_m, s.planes);
  r.plane_diopters = planes.all_diopters();
  r.plane_index = planes.IndexMap(scene.depth_m);
  const cv::Mat source = s.mix_encoded ? LinearToSrgb(scene.color) : scene.color;
  const auto t0 = std::chrono::steady_clock::now();
  if (s.model == GatherModel::kTree) {
    r.tree = BuildTree(eye, MakePupilGrid(s.rays), planes, scene.focal_px);
    r.ray_count = r.tree.ray_count;
    r.border_band_px = std::max(r.tree.MaxOffsetX(), r.tree.MaxOffsetY());
    r.build_ms = MsSince(t0);
    const auto t1 = std::chrono::steady_clock::now();
    r.image = Gather(r.tree, source, r.plane_index, s.window);
    r.gather_ms = MsSince(t1);
  } else {
    const int n = s.lattice_radius > 0 ? s.lattice_radius : eye.higher_order ? kHigherOrderLattice
                                                                : ChooseLattice(MaxBlurPx(eye, planes, scene.focal_px));
    r.footprints = MakeFootprintRays(eye, n, planes, scene.focal_px);
    r.ray_count = r.footprints.ray_count();
    r.border_band_px = r.footprints.reach_px();
    const PlanePyramid pyramid(source, r.plane_index, planes.count(), r.footprints.max_level(),
                               FootprintPad(r.footprints), s.border);
    r.build_ms = MsSince(t0);
    const auto t1 = std::chrono::steady_clock::now();
    r.image = GatherFootprints(r.footprints, source, r.plane_index, pyramid, s.window);
    r.gather_ms = MsSince(t1);
  }
  if (s.mix_encoded) r.image = SrgbToLinear(r.image);
  return r;
}

}  // namespace lgtsim
