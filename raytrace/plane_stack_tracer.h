// The distributed ray tracer over the plane-discretized scene: the paper's
// baseline (an OptiX ray tracer over the same planes) on Embree 3. Shooting
// the tree's own rays (`grid`) it gives the light-gathering tree's image,
// which checks both; shooting stratified pupil samples it converges to the
// continuous-pupil image of the same plane stack, the reference for every
// gather's sampling error. Plane k is opaque Embree geometry exactly where
// plane(q) <= k (the optics model's stopping rule), so Embree's first hit is
// the plane where the rule stops a ray; crossings within kGuardPx of a cell
// edge are re-decided with CellAt, so plane choices equal the tree's bit for
// bit. With Reconstruction::kLinear the rays instead read the images
// interpolated between pixel centres (the footprint gather's model) by a
// direct plane walk. Rows run in parallel; each pixel sums in a fixed order,
// so the image does not depend on the thread count. Design notes and
// measurements: docs/ray-tracer.md. Errors throw lgtsim::Error.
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

// How a ray reads the plane images at its crossing. kNearest: the optics
// model's cell, round(offset) (Embree's occupancy geometry; equal to the
// tree). kLinear: the images linearly interpolated between pixel centres, as
// the footprint gather reads them: the ray is a beam whose crossing of plane
// k takes the interpolated fraction A on plane k (hit), N on nearer planes
// (disocclusion: the previous crossing's interpolated colour) and passes on
// with 1 - A - N. It walks the planes directly (no Embree: a fractional
// coverage has no first hit). With stratified samples it converges to the
// continuous-pupil image the footprint gather approximates. With
// `plane_merge_px` (one tolerance per plane) a linear ray sees each run of
// consecutive planes of one tolerance through which its crossing moves by at
// most that many pixels (either axis) as one plane at the middle of the run's
// crossings: hit if the tap's plane is in the run, nearer if before it (the
// footprint gather's plane groups, `render --plane-merge`; the tolerances
// from lgt/render.h's PlaneMergeTolerances). With `crossing_scale` (one per
// plane, core/planes.h) a linear ray reads plane k at its crossing's offset
// scaled about the plane's centre, before the runs are formed: the footprint
// gather's spread match on level-0 planes (its FootprintRays::crossing_scale,
// `trace --match-spread`), so the default render and this trace compare
// exactly.
enum class Reconstruction { kNearest, kLinear };

// planes must match the tracer's plane stack; rays is the grid's NR.
struct TraceSettings : PlaneModelSettings {
  int spp = 256;  // stratified: samples per pixel, >= 1
  PupilSampling sampling = PupilSampling::kStratified;
  uint64_t seed = 1;                            // stratified
  TraceMethod method = TraceMethod::kPacket16;  // kNearest only
  Reconstruction reconstruction = Reconstruction::kNearest;
  std::vector<double> plane_merge_px;         // kLinear only, per plane; empty = every plane on its own
  std::vector<CrossingScale> crossing_scale;  // kLinear only, per plane; empty = read at the crossing
  // Called after each finished output row with (rows done, rows in total),
  // from worker threads, one call at a time.
  std::function<void(int, int)> progress;
};

struct TraceStats {
  int64_t rays = 0;        // rays traced
  int rays_per_pixel = 0;  // NR actually used (grid) or spp
  double trace_ms = 0;     // tracing only (Embree queries, rule, sums)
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

  // Builds the Embree scene over `stack` (the tree's plane stack: pass the
  // renderer's, lgt/render.h's Renderer::stack(), to trace exactly what it
  // gathers), or over MakePlaneStack(scene, plane_count). Border rectangles
  // extend `margin_px` beyond the image; a later trace whose rays reach
  // further rebuilds with a larger margin. The scene's images are shared, not
  // copied; the scene's depth is not read.
  PlaneStackTracer(const RgbdScene& scene, PlaneStack stack, int margin_px = 64);
  PlaneStackTracer(const RgbdScene& scene, int plane_count, int margin_px = 64);
  ~PlaneStackTracer();
  PlaneStackTracer(PlaneStackTracer&&) noexcept;
  PlaneStackTracer& operator=(PlaneStackTracer&&) noexcept;

  const DepthPlanes& planes() const;
  const cv::Mat& plane_index() const;  // CV_8UC1, full image
  const PlaneStack& stack() const;     // planes() and plane_index() together
  int64_t rectangle_count() const;     // occupancy rectangles over all planes
  double build_ms() const;             // the last BVH build (occupancy geometry)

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
  cv::Mat TraceLinear(const Eye& eye, const TraceSettings& settings, cv::Rect window, TraceStats& stats);
  std::unique_ptr<Impl> impl_;
};

}  // namespace lgtsim
