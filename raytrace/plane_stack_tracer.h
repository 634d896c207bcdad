// The distributed ray tracer over the plane-discretized scene (issue 3): the
// paper's baseline (an OptiX ray tracer over the same planes, section 6),
// here on Embree 3 on the CPU. It has two jobs. Shooting the tree's own rays
// (`grid` sampling) it must give the light-gathering tree's image, which
// checks both; shooting stratified pupil samples (`stratified`) it converges
// to the continuous-pupil image of the same plane stack, the reference for
// the tree's sampling error.
//
// Geometry, in eye space (metres, x right, y up, z forward from the pupil):
// plane k of the DepthPlanes stands at z_k = 1 / D_k. The cell of image
// pixel (i, j) on it is the square [i - 1/2, i + 1/2] x [j - 1/2, j + 1/2]
// around the pixel's viewing direction ((i - cx0) / f, -(j - cy0) / f),
// scaled by z_k / f_px, with (cx0, cy0) the image centre. The ray of output
// pixel c from pupil point p with slope s (eqs. 1-3) is p + (s + theta_c) z;
// it crosses plane k in the cell c + f (p D_k + s), y flipped: exactly
// CellAt's offset (optics-model.md, "Rays"). The rule of "Gathering", walking
// front to back, stops a ray at the first plane k whose cell q has
// plane(q) <= k (== k: a hit, colour I(q); < k: a disocclusion, colour I of
// the previous plane's cell, I(c) for k = 0). So plane k is built as opaque
// geometry exactly where plane(q) <= k: one Embree quad geometry per plane
// (geometry ID = k), its cells merged into maximal row runs and the runs into
// rectangles; rectangles on the image border are extended outwards by a
// margin wider than any ray's offset, which is the border clamp. The last
// plane is then one rectangle and every ray stops. Embree's first hit along
// the ray (BVH traversal and intersection, no callbacks) is the plane where
// the rule stops it; its geometry ID is the plane.
//
// Exactness: the tree rounds f (p D_k + s) in double with std::lround;
// Embree intersects in float. The two can differ only where the crossing
// lies within Embree's float error of a cell edge (a half-integer). Each
// crossing whose double offset is within kGuardPx of a half-integer (in x or
// y) is "ambiguous"; only those are re-decided with CellAt itself: an
// ambiguous plane in front of Embree's hit that CellAt says is occupied
// stops the ray there, an ambiguous hit plane that CellAt says is free lets
// the ray walk on (CellAt at each further plane, rare). Outside the guard
// band both round the same way, so the tracer's plane choice and cell
// indices equal the tree's bit for bit (the test
// PlaneStackTracer.EmbreeAgreesWithCellAtOutsideGuardBand measures Embree's
// disagreements, see below; kGuardPx is 1/64 px). The colour
// cells are always CellAt's. For `grid`, whose offsets are the same for
// every pixel (isoplanatic), the offsets and the ambiguous planes are
// tabulated once per ray; for `stratified` they are computed per ray (a few
// flops per plane, no memory traffic). Sums are in double, weights 1/NR (or
// 1/spp) applied once, so the result equals the tree's weighted float sums
// to float rounding (the equivalence tests ask for 1e-5).
//
// Queries: rays of 16 adjacent pixels of a row with the same pupil sample
// go to Embree together with rtcIntersect16, marked
// RTC_INTERSECT_CONTEXT_FLAG_COHERENT (for `grid` they share their origin
// and differ in direction by under a pixel's angle per lane; the coherent
// flag alone makes them 3x faster than the same packets marked incoherent).
// For `stratified` each pixel's samples are traced in the raster order of
// their strata (InStratumOrder: the inverse concentric map gives each point's
// stratum), so a packet's lanes hold nearby pupil points: the same points and
// estimate, about 15 % faster than the sampler's scrambled order. The scene
// is built RTC_SCENE_FLAG_ROBUST (watertight traversal on the shared
// diagonal of a quad's triangles, which the guard band does not cover; it
// costs about 6 %) at RTC_BUILD_QUALITY_HIGH. Rows run in parallel with TBB;
// each pixel sums its rays in a fixed order, so the image does not depend on
// the thread count. Two slower methods are kept for measurement: kSingleRay
// (rtcIntersect1 on the same occupancy geometry) and kFilterFunction, the
// plain baseline of the issue: each plane one full quad, an intersection
// filter function that computes the cell with CellAt and rejects the hit
// when plane(q) > k, rtcIntersect1 per ray.
//
// Measured on this 2-core Xeon (AVX-512), Motorcycle quarter size 741 x 500,
// 14 planes, depth scale 0.4, S = 3, 4 mm pupil, 317 rays per pixel (117 M
// rays), `lgtsim trace --method M`: wall-clock rays/s with both cores (load
// about 2 from other work), and rays per second of the process's CPU time
// with --threads 1, less its 0.23 s start-up (load 4 to 6; CPU time is the
// steadier figure on a shared machine):
//                                                           2 cores, wall   per core, CPU
//   filter    rtcIntersect1 + filter function, full planes    7.7 Mrays/s    3.8 Mrays/s
//   single    rtcIntersect1, occupancy geometry              13.8            6.9
//   packet16  rtcIntersect16, occupancy geometry             42.6           21.0
//   packet16  stratified, 317 spp in stratum order           15.5            7.6
// (the first three with the grid's rays.)
// The stratified rate pays for its samples: StratifiedPupil's sin/cos, the
// stratum sort and the per-ray guard-band arithmetic are about half its
// time. Tried and dropped: 4 x 4 pixel tiles per packet instead of 1 x 16
// rows, and rtcIntersectNM streams of 16 to 64 such packets: both within
// 5 % of packet16, no faster. The tree's gather of the same image takes
// 150 ms on one core: the same 117 M ray paths in 1/37 of packet16's CPU time.
// The BVH over the 11,463 occupancy rectangles builds in about 7 ms.
// Precision: of 400,000 random rays over a 741 x 500 two-plane checkerboard
// (f = 995 px), 5 got a different plane from Embree than from CellAt, all
// within 6e-6 px of a cell edge, 2500 times inside kGuardPx.
//
// Errors throw lgtsim::Error (Embree's own through EmbreeDevice).
#pragma once
#include <opencv2/core.hpp>

#include <cstdint>
#include <functional>
#include <memory>
#include <vector>

#include "core/eye.h"
#include "core/planes.h"
#include "core/scene.h"

namespace lgtsim {

enum class PupilSampling {
  kGrid,        // the tree's rays: TraceEyeRays(eye, MakePupilGrid(rays).points), weight 1/NR
  kStratified,  // StratifiedPupil(spp, seed, row * width + col), weight 1/spp
};

enum class TraceMethod {
  kPacket16,        // rtcIntersect16 over the occupancy geometry (the default)
  kSingleRay,       // rtcIntersect1 over the occupancy geometry
  kFilterFunction,  // rtcIntersect1 over full planes with a filter function (the plain baseline)
};

// "grid", "stratified"; "packet16", "single", "filter" (the command line's
// parsers are in app/cli_options.h).
const char* Name(PupilSampling sampling);
const char* Name(TraceMethod method);

struct TraceSettings {
  int planes = 14;        // NP (must match the tracer's plane stack)
  int rays = 314;         // grid: requested NR, the closest pupil grid is used (314 -> 317)
  int spp = 256;          // stratified: samples per pixel, >= 1
  PupilSampling sampling = PupilSampling::kStratified;
  uint64_t seed = 1;      // stratified
  cv::Rect window;        // output window in full-image pixels; empty = whole image
  bool mix_encoded = false;  // mix sRGB-encoded values (the paper, literally); default linear
  TraceMethod method = TraceMethod::kPacket16;
  // Called after each finished output row with (rows done, rows in total),
  // from worker threads, one call at a time.
  std::function<void(int, int)> progress;
};

struct TraceStats {
  int64_t rays = 0;          // rays traced
  int rays_per_pixel = 0;    // NR actually used (grid) or spp
  double trace_ms = 0;       // tracing only (Embree queries, rule, sums)
  double rays_per_s = 0;
  double build_ms = 0;       // BVH builds done inside this call (margin growth), else 0
  int64_t guard_checks = 0;  // ambiguous crossings re-decided with CellAt
  int64_t corrections = 0;   // of those, the ones where CellAt overruled Embree's float decision
};

class PlaneStackTracer {
 public:
  // Embree's float decisions are re-checked within this distance (pixels) of
  // a cell edge; see the header comment.
  static constexpr double kGuardPx = 1.0 / 64.0;

  // Builds the plane stack of `scene` (DepthPlanes::ForDepth, IndexMap: the
  // tree's) and the Embree scene. Border rectangles extend `margin_px` beyond
  // the image; a later trace whose rays reach further rebuilds with a larger
  // margin. The scene's images are shared, not copied.
  PlaneStackTracer(const RgbdScene& scene, int plane_count, int margin_px = 64);
  ~PlaneStackTracer();
  PlaneStackTracer(PlaneStackTracer&&) noexcept;
  PlaneStackTracer& operator=(PlaneStackTracer&&) noexcept;

  const DepthPlanes& planes() const;
  const cv::Mat& plane_index() const;   // CV_8UC1, full image
  int64_t rectangle_count() const;      // occupancy rectangles over all planes
  double build_ms() const;              // the last BVH build (occupancy geometry)

  // The simulated view of the window (CV_32FC3, linear). Throws on a bad eye
  // or settings. Runs its rows in parallel itself; one Trace at a time per
  // tracer (it may rebuild the rectangles for a wider margin).
  cv::Mat Trace(const Eye& eye, const TraceSettings& settings, TraceStats* stats = nullptr);

  // Embree's raw answer for one ray of output pixel (cx, cy): the plane of the
  // first occupancy rectangle it meets, without the guard-band check, or -1
  // on a miss. For tests of the precision claim above.
  int EmbreeFirstPlane(const PupilRay& ray, int cx, int cy);

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

}  // namespace lgtsim
