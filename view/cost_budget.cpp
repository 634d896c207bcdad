#include "view/cost_budget.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <mutex>
#include <optional>
#include <thread>
#include <utility>
#include <vector>

#include <tbb/global_control.h>
#include <tbb/task_arena.h>

#include "core/error.h"
#include "core/zernike.h"
#include "lgt/diffraction.h"
#include "lgt/footprint_gather.h"
#include "lgt/model_budget.h"
#include "lgt/packed_tree.h"

namespace lgtsim {

namespace {
// Seconds of one thread's CPU time, fitted to build/bench/cost_model_check
// (Motorcycle at 741x500, 1482x1000 and 2964x2000, blur 1 to 100 px, both
// gathers, lattice 8 to 48, 14 to 255 planes, 314 to 4096 rays, on the
// 2-core development machine; reports/cost_model.md has the table):
// per output pixel, the plane stack, the output and the passes over the
// image every render makes (both gathers at blur 1: 30-37 ns); per padded
// pixel, the footprint pyramid's padding and channels (blur 1: 25 ns), each
// colour level (blur 30 and 100: 13 ns) and each plane level it builds
// (1482x1000, blur 30: 20 ns); per cell and plane, building the footprint
// rays (lattice 16, 32, 48 and 255 planes: 2.3-2.7 us); per output pixel
// and tap, the footprint gather's taps (FootprintWork): of whole groups
// 0.04 ns (lattice 8 and 32 at 30 D, blur 30 and 100: 0.04-0.07), of others
// 0.09 ns while the groups' steps fit the cache (blur 1 and 3, lattice 16,
// 2964x2000 at blur 30: 0.05-0.14), rising to 6 times that from 2,000 to
// 14,000 groups (lattice 48 at 30 D, 12 mm, 11,601 groups: 0.52 ns; lattice
// 64 at 3 D, 8 mm, 117,333 groups: 0.50 ns, on a 256x128 crop); the tree's
// build per ray and plane (4096 rays x 14 planes, 1024 x 64: 130 ns) and its
// gather per output pixel and run visited (blur 3 to 100, 314 to 15,600
// rays: 0.5-1.7 ns; 1 ns), 4 times that from 20,000 to 100,000 runs (1,048,576
// rays x 255 planes at 3 D, 8 mm, on a 128x64 crop: 4.4 ns; its build 36.8 s,
// 137 ns a step).
constexpr double kPixel = 30e-9;
constexpr double kPadded = 25e-9, kColourLevel = 13e-9, kPlaneLevel = 20e-9, kFootprintRay = 2.6e-6;
constexpr double kWholeTap = 0.04e-9, kTap = 0.09e-9;
constexpr double kRayPlane = 130e-9, kRunVisit = 1.0e-9;
constexpr double kAiryPerSecond = 5e6;  // kernel samples: 2.3e9 of them (f = 10 px) ran past 120 s
// Memory, against the peak resident set less that before the render (the
// table): an image pixel holds the plane map and the renderer's copy of the
// scene (14 B), an output pixel the output (12 B; the two measured: 26 to
// 32 B); a padded pixel the pyramid's plane map (as bytes and floats) and
// colour (17 B), 12 B a colour level and 16 B a plane level; a packed tree
// run and its node ~64 B, a ray and plane of the tree's build 12.5 B
// (65,536 rays x 255 planes: 209 MB); a footprint 24 B and a plane group's
// step in the gather ~200 B (lattice 64 at 3 D, 8 mm: 117,333 groups, 52 MB
// on a crop).
constexpr double kPixelBytes = 14, kOutputBytes = 12, kPaddedBytes = 17, kColourLevelBytes = 12,
                 kPlaneLevelBytes = 16;
constexpr double kRunBytes = 64, kRayPlaneBytes = 12.5, kFootprintBytes = 24, kGroupBytes = 200;
// Above these the tree or the footprint rays are not built to be counted
// (their build alone would take about half a second): the tree's work is
// extrapolated from smaller trees, the footprint gather's bounded from each
// plane's blur.
constexpr double kCountedTreeSteps = 4e6, kCountedFootprints = 2e5;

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

// The samples a footprint's tent weights touch along one axis (lgt's
// TentWeights: sample j has weight iff its tent (j - 1, j + 1) meets the box).
double AxisTaps(double x, double w) {
  if (w < 1e-6) return x == std::floor(x) ? 1 : 2;
  return std::min(4.0, std::ceil(x + w / 2 + 1) - std::floor(x - w / 2 - 1) - 1);
}

// The threads a render may use: `threads`, or TBB's limit (--threads sets it
// through global_control, which the arena's concurrency does not show), at
// most the cores.
int Threads(int threads) {
  if (threads <= 0)
    threads = std::min<int>(tbb::this_task_arena::max_concurrency(),
                            tbb::global_control::active_value(tbb::global_control::max_allowed_parallelism));
  return std::max(1, std::min<int>(threads, std::thread::hardware_concurrency()));
}

}  // namespace

TreeWork CountTreeWork(const RenderSettings& s, const PlaneStack& stack, const RgbdScene& scene,
                       const Eye& eye) {
  std::vector<double> beyond(stack.count() + 1, 0);  // share of pixels on plane >= k
  for (int y = 0; y < stack.index.rows; ++y) {
    const uchar* row = stack.index.ptr<uchar>(y);
    for (int x = 0; x < stack.index.cols; ++x) beyond[row[x]] += 1;
  }
  for (int k = stack.count() - 1; k >= 0; --k) beyond[k] += beyond[k + 1];
  for (double& b : beyond) b /= double(stack.index.total());
  auto count = [&](int rays) {
    const PackedTree packed =
        PackTree(BuildTree(eye, MakePupilGrid(rays), stack.planes, scene.focal_px), scene.width());
    double visits = 0;
    for (size_t r = 1; r < packed.nodes.size(); ++r) visits += beyond[packed.nodes[r].first_plane];
    return std::make_pair(visits, double(packed.nodes.size()));
  };
  if (double(s.rays) * s.planes <= kCountedTreeSteps) {
    const auto [visits, runs] = count(s.rays);
    return {visits, runs, true};
  }
  // Extrapolated from the trees of R and R / 4 rays, R the most counted:
  // runs grow as rays^a, a from 0.64 (255 planes, blur 24 px: 1000 to 15,600
  // rays) to 1 (14 planes, blur 358 px); within 15 % at 10x the rays.
  const int r1 = std::max(4, int(kCountedTreeSteps / s.planes)), r0 = r1 / 4;
  const auto [v1, n1] = count(r1);
  const auto [v0, n0] = count(r0);
  const double x = double(s.rays) / r1;
  auto grow = [&](double at1, double at0) {
    const double a = std::clamp(std::log(std::max(at1, 1.0) / std::max(at0, 1.0)) / std::log(4.0), 0.5, 1.0);
    return at1 * std::pow(x, a);
  };
  return {grow(v1, v0), std::min(grow(n1, n0), double(s.rays) * s.planes), false};
}

FootprintWork CountFootprintWork(const FootprintRays& rays, cv::Size image) {
  FootprintWork w;
  w.cells = rays.ray_count();
  w.groups = int(rays.groups.size());
  const int np = rays.plane_count;
  for (int r = 0; r < rays.ray_count(); ++r)
    for (int g = rays.group_begin[r]; g < rays.group_begin[r + 1]; ++g) {
      const FootprintGroup& group = rays.groups[g];
      const Footprint& f = group.footprint;
      const double n = std::ldexp(1.0, f.level), shift = f.level == 0 ? 0 : 0.5;
      const double taps = AxisTaps((f.ox + shift) / n, f.wx / n) * AxisTaps((f.oy + shift) / n, f.wy / n);
      if (group.first == 0 && group.last == np - 1)
        w.whole_taps += taps;
      else
        (f.level == 0 ? w.base_taps : w.level_taps) += taps;
    }
  const PyramidPlanes wanted = PyramidPlanesFor(rays);
  for (int k = 0; k + 1 < np; ++k) {
    int top = 0;
    for (size_t L = 0; L < wanted.size(); ++L)
      if (k < int(wanted[L].size()) && wanted[L][k]) top = int(L) + 1;
    w.plane_levels += top;
  }
  w.colour_levels = rays.max_level();
  const double pad = FootprintPad(rays);
  w.padded_pixels = (image.width + 2 * pad) * (image.height + 2 * pad);
  return w;
}

namespace {
// CountFootprintWork's bound without the rays: every cell its own group on
// every plane, its footprint the cell's share of the plane's blur.
FootprintWork BoundFootprintWork(const Eye& eye, const DepthPlanes& planes, double focal_px, int n,
                                 cv::Size image) {
  FootprintWork w;
  w.cells = int(PupilCells(n).size());
  w.groups = w.cells * planes.count();
  double reach = 0;
  for (int k = 0; k < planes.count(); ++k) {
    const double blur = 2 * MaxRayOffsetPx(eye, planes.diopters(k), focal_px), fw = blur / (2 * n);
    const int level = fw < 2 ? 0 : int(std::floor(std::log2(fw)));
    const double axis = std::min(4.0, std::ceil(std::ldexp(fw, -level)) + 2);
    (level == 0 ? w.base_taps : w.level_taps) += w.cells * axis * axis;
    w.colour_levels = std::max(w.colour_levels, double(level));
    reach = std::max(reach, blur / 2 + fw);
  }
  w.plane_levels = (planes.count() - 1) * w.colour_levels;
  const double pad = reach + 32;
  w.padded_pixels = (image.width + 2 * pad) * (image.height + 2 * pad);
  return w;
}

int LatticeFor(const Eye& eye, const DepthPlanes& planes, double focal_px, int lattice_radius) {
  if (lattice_radius > 0) return lattice_radius;
  if (eye.higher_order && HasOrderAboveTwo(*eye.higher_order)) return kHigherOrderLattice;
  return ChooseLattice(MaxBlurPx(eye, planes, focal_px));
}
}  // namespace

// The plane stack of (scene, planes), kept for the next estimate: the viewer
// estimates every message's frame over one scene, and the index map is a pass
// over every pixel (17 ms a message at 1482x1000). The kept depth map holds
// its buffer, so the same data pointer is the same scene.
PlaneStack StackFor(const RgbdScene& scene, int planes) {
  static std::mutex mutex;
  static cv::Mat depth;
  static int count = 0;
  static std::optional<PlaneStack> stack;
  std::lock_guard lock(mutex);
  if (!stack || depth.data != scene.depth_m.data || depth.size() != scene.depth_m.size() || count != planes) {
    stack = MakePlaneStack(scene, planes);
    depth = scene.depth_m;
    count = planes;
  }
  return *stack;
}

CostEstimate EstimateRender(const RenderSettings& s, const RgbdScene& scene, const Eye& eye, int renders,
                            int threads) {
  const cv::Size size = s.window.empty() ? scene.color.size() : s.window.size();
  const double pixels = double(size.area()), planes = s.planes, full = double(scene.color.size().area());
  const PlaneStack stack = StackFor(scene, s.planes);
  CostEstimate e;
  double cpu = full * kPixel;
  e.bytes = full * kPixelBytes + pixels * kOutputBytes;
  char what[200];
  if (s.model == GatherModel::kTree) {
    const TreeWork t = CountTreeWork(s, stack, scene, eye);
    const double spill = std::clamp((t.runs - 2e4) / 8e4, 0.0, 1.0);  // the packed runs leave the cache
    cpu += double(s.rays) * planes * kRayPlane + pixels * t.visits * kRunVisit * (1 + 3 * spill);
    e.bytes += t.runs * kRunBytes + double(s.rays) * planes * kRayPlaneBytes;
    std::snprintf(what, sizeof what, "tree gather, %d rays x %.0f planes (%.0f runs) over %dx%d pixels",
                  s.rays, planes, t.runs, size.width, size.height);
  } else {
    const int n = LatticeFor(eye, stack.planes, scene.focal_px, s.lattice_radius);
    const double footprints = double(PupilCells(n).size()) * planes;
    const FootprintWork w =
        footprints <= kCountedFootprints
            ? CountFootprintWork(MakeFootprintRays(eye, n, stack.planes, scene.focal_px, s.plane_merge_px),
                                 scene.color.size())
            : BoundFootprintWork(eye, stack.planes, scene.focal_px, n, scene.color.size());
    const double spill = std::clamp((w.groups - 2000.0) / 12000, 0.0, 1.0);  // the steps leave the cache
    cpu += footprints * kFootprintRay +
           w.padded_pixels * (kPadded + w.colour_levels * kColourLevel + w.plane_levels * kPlaneLevel) +
           pixels * (w.whole_taps * kWholeTap + (w.base_taps + w.level_taps) * kTap * (1 + 5 * spill));
    e.bytes += footprints * kFootprintBytes + w.groups * kGroupBytes +
               w.padded_pixels *
                   (kPaddedBytes + w.colour_levels * kColourLevelBytes + w.plane_levels * kPlaneLevelBytes);
    std::snprintf(
        what, sizeof what,
        "footprint gather, %d cells (lattice %d) in %d plane groups x %.0f planes over %dx%d pixels", w.cells,
        n, w.groups, planes, size.width, size.height);
  }
  e.seconds = cpu * renders / Threads(threads);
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
