#include "view/cost_budget.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "core/error.h"
#include "lgt/diffraction.h"
#include "lgt/footprint_gather.h"
#include "lgt/model_budget.h"

namespace lgtsim {

namespace {
constexpr double kTreeBuildPerSecond = 3e6;   // ray-plane nodes
constexpr double kTreeVisitsPerSecond = 2e9;  // node visits
constexpr double kFootprintPerSecond = 1e9;   // pixel x cell x plane
constexpr double kAiryPerSecond = 5e6;        // kernel samples: 2.3e9 of them (f = 10 px) ran past 120 s
constexpr double kStackBytesPerPixel = 16 * 4.0 / 3;  // a plane's RGBA float and its pyramid
constexpr double kNodeBytes = 32;

std::string Duration(double s) {
  char buf[48];
  if (s < 120)
    std::snprintf(buf, sizeof buf, "%.0f s", s);
  else if (s < 7200)
    std::snprintf(buf, sizeof buf, "%.0f minutes", s / 60);
  else
    std::snprintf(buf, sizeof buf, "%.1f hours", s / 3600);
  return buf;
}
}  // namespace

CostEstimate EstimateRender(const RenderSettings& s, const RgbdScene& scene, const Eye& eye, int renders) {
  const cv::Size size = s.window.empty() ? scene.color.size() : s.window.size();
  const double pixels = double(size.area()), planes = s.planes, full = double(scene.color.size().area());
  CostEstimate e;
  char what[160];
  if (s.model == GatherModel::kTree) {
    const double rays = s.rays;
    // The blur bounds how many of the rays stay apart (merged nodes are
    // visited once); the depth scan only when the bound without it is high.
    double visits = rays;
    if (pixels * planes * rays / kTreeVisitsPerSecond > 1) {
      // The largest blur is at an end of the depth range (ChooseModel's bound,
      // without its plane histogram: a viewer checks every message's frame).
      double z_min, z_max;
      cv::minMaxLoc(scene.depth_m, &z_min, &z_max);
      double blur = 0;
      for (const double D : {1 / z_min, 1 / z_max})
        blur = std::max(blur, 2 * MaxRayOffsetPx(eye, D, scene.focal_px));
      visits = std::min(rays, 1 + blur * blur);
    }
    e.seconds = rays * planes / kTreeBuildPerSecond + pixels * planes * visits / kTreeVisitsPerSecond;
    e.bytes = full * planes * kStackBytesPerPixel + rays * planes * kNodeBytes;
    std::snprintf(what, sizeof what, "tree gather, %.0f rays x %.0f planes over %dx%d pixels", rays, planes,
                  size.width, size.height);
  } else {
    int n = s.lattice_radius;
    if (n == 0) n = eye.higher_order ? kHigherOrderLattice : 4;  // the HOA lattice, or ChooseLattice's cap
    const double cells = double(PupilCells(n).size());
    e.seconds = pixels * cells * planes / kFootprintPerSecond;
    e.bytes = full * planes * kStackBytesPerPixel;
    std::snprintf(what, sizeof what,
                  "footprint gather, %.0f cells (lattice %d) x %.0f planes over %dx%d pixels", cells, n,
                  planes, size.width, size.height);
  }
  e.seconds *= renders;
  e.what = what;
  return e;
}

CostEstimate EstimateAiry(double pupil_mm, double focal_px) {
  CostEstimate e;
  double samples = 0;
  for (const double nm : {450.0, 555.0, 650.0}) {
    const double zero = AiryFirstZeroPx(pupil_mm, nm, focal_px);
    const double R = std::max(2.0, std::ceil(16 * zero));
    Require(R <= 1024, "diffraction: the Airy pattern would reach " + std::to_string(int(R)) +
                           " px (first zero " + std::to_string(zero) + " px); lower the focal length");
    const double sub = std::max(9.0, std::ceil(18 / (2 * zero)));
    samples += (2 * R + 1) * (2 * R + 1) * sub * sub;
    e.bytes = std::max(e.bytes, (2 * R + 1) * (2 * R + 1) * 8.0);
  }
  e.seconds = samples / kAiryPerSecond;
  char what[160];
  std::snprintf(what, sizeof what, "--diffraction's Airy kernels, %.3g samples (first zero %.3g px)", samples,
                AiryFirstZeroPx(pupil_mm, 555, focal_px));
  e.what = what;
  return e;
}

void RequireWithinBudget(const std::string& command, const CostEstimate& e, const Budget& b,
                         const std::string& advice) {
  const double gb = e.bytes / 1e9;
  if (e.seconds <= b.max_seconds && gb <= b.max_gb) return;
  char buf[160];
  std::snprintf(buf, sizeof buf, "about %s and %.2f GB", Duration(e.seconds).c_str(), gb);
  std::string m = command + ": " + e.what + " would take " + buf + ", beyond ";
  m += e.seconds > b.max_seconds ? "--max-seconds " + Duration(b.max_seconds) : "";
  if (gb > b.max_gb) {
    std::snprintf(buf, sizeof buf, "%s--max-memory %g GB", e.seconds > b.max_seconds ? " and " : "",
                  b.max_gb);
    m += buf;
  }
  throw Error(m + "; " + advice + ", or raise " +
              (e.seconds > b.max_seconds ? std::string("--max-seconds") : std::string("--max-memory")) +
              " if it is meant");
}

}  // namespace lgtsim
