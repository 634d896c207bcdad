#include "raytrace/plane_stack_tracer.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <limits>
#include <mutex>
#include <numbers>
#include <optional>

#include "core/error.h"
#include "core/image.h"
#include "core/pupil.h"
#include "core/timer.h"
#include "raytrace/embree_scene.h"

namespace lgtsim {

const char* Name(PupilSampling s) { return s == PupilSampling::kGrid ? "grid" : "stratified"; }
const char* Name(TraceMethod m) {
  switch (m) {
    case TraceMethod::kPacket16: return "packet16";
    case TraceMethod::kSingleRay: return "single";
    case TraceMethod::kFilterFunction: return "filter";
  }
  return "?";
}

namespace {

// A rectangle of whole cells, inclusive bounds.
struct CellRect {
  int x0, x1, y0, y1;
};

// Cells with plane(q) <= k, as maximal runs per row merged downwards into
// rectangles when the next row has the identical run.
std::vector<CellRect> OccupancyRects(const cv::Mat& plane_index, int k) {
  std::vector<CellRect> rects;
  std::vector<std::pair<int, int>> prev_runs, runs;
  std::vector<int> prev_ids, ids;
  for (int y = 0; y < plane_index.rows; ++y) {
    const uchar* p = plane_index.ptr<uchar>(y);
    runs.clear();
    for (int x = 0; x < plane_index.cols;) {
      if (p[x] > k) {
        ++x;
        continue;
      }
      const int x0 = x;
      while (x < plane_index.cols && p[x] <= k) ++x;
      runs.emplace_back(x0, x - 1);
    }
    ids.clear();
    size_t j = 0;
    for (const auto& run : runs) {
      while (j < prev_runs.size() && prev_runs[j].first < run.first) ++j;
      if (j < prev_runs.size() && prev_runs[j] == run) {
        rects[prev_ids[j]].y1 = y;
        ids.push_back(prev_ids[j]);
      } else {
        ids.push_back(static_cast<int>(rects.size()));
        rects.push_back({run.first, run.second, y, y});
      }
    }
    std::swap(prev_runs, runs);
    std::swap(prev_ids, ids);
  }
  return rects;
}

// Within kGuardPx of a half-integer: the cell edge where float and double may round differently.
inline bool NearCellEdge(double offset_px) {
  const double frac = offset_px - std::floor(offset_px);
  return std::abs(frac - 0.5) < PlaneStackTracer::kGuardPx;
}

// The unit-square point that Shirley and Chiu's concentric map sends to disc
// point (x, y): the inverse of ConcentricDisc.
std::pair<double, double> InverseConcentric(double x, double y) {
  const double r = std::sqrt(x * x + y * y);
  if (r == 0) return {0.5, 0.5};
  double a, b;
  if (std::abs(x) >= std::abs(y)) {  // |b| <= |a|: theta = pi/4 b/a
    a = x > 0 ? r : -r;
    b = a * std::atan(y / x) * (4 / std::numbers::pi);
  } else {  // theta = pi/2 - pi/4 a/b
    b = y > 0 ? r : -r;
    a = b * std::atan(x / y) * (4 / std::numbers::pi);
  }
  return {(a + 1) / 2, (b + 1) / 2};
}

// A pixel's stratified samples sorted by their stratum (raster order of the
// k x k strata StratifiedPupil jitters in, k = ceil(sqrt(spp))), so the i-th
// sample of neighbouring pixels lies in about the same place on the pupil and
// a packet of 16 pixels' i-th rays is coherent. Only the order changes: the
// same points, a deterministic order, the same estimate.
std::vector<DiscPoint> InStratumOrder(const std::vector<DiscPoint>& points, int spp) {
  if (spp < 4) return points;  // one or two strata per side: nothing to gain
  const int k = static_cast<int>(std::ceil(std::sqrt(double(spp))));
  std::vector<int> stratum(points.size()), start(size_t(k) * k + 1, 0);
  for (size_t i = 0; i < points.size(); ++i) {
    const auto [u, v] = InverseConcentric(points[i].first, points[i].second);
    const int sx = std::clamp(static_cast<int>(u * k), 0, k - 1),
              sy = std::clamp(static_cast<int>(v * k), 0, k - 1);
    stratum[i] = sy * k + sx;
    ++start[stratum[i] + 1];
  }
  for (size_t c = 1; c < start.size(); ++c) start[c] += start[c - 1];  // counting sort, stable
  std::vector<DiscPoint> sorted(points.size());
  for (size_t i = 0; i < points.size(); ++i) sorted[start[stratum[i]]++] = points[i];
  return sorted;
}

struct Counters {
  int64_t guard_checks = 0, corrections = 0;
};

// Intersection context for the filter-function baseline: Embree hands the
// context pointer to the filter, which reads the ray's analytic form from it.
struct FilterContext {
  RTCIntersectContext base;  // first member: Embree sees only this
  const PlaneStackTracer::Impl* impl;
  const PupilRay* ray;
  int cx, cy;
};

// One Embree ray from `org` along `dir` over [0, inf), every mask bit, time,
// id and flags 0, and no hit yet: the single-ray queries' common start.
RTCRayHit UnhitRay(const float org[3], const float dir[3]) {
  RTCRayHit rh{};
  rh.ray.org_x = org[0];
  rh.ray.org_y = org[1];
  rh.ray.org_z = org[2];
  rh.ray.dir_x = dir[0];
  rh.ray.dir_y = dir[1];
  rh.ray.dir_z = dir[2];
  rh.ray.tnear = 0.0f;
  rh.ray.tfar = std::numeric_limits<float>::infinity();
  rh.ray.mask = 0xffffffffu;
  rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
  rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
  return rh;
}

}  // namespace

struct PlaneStackTracer::Impl {
  std::unique_ptr<EmbreeDevice> device = std::make_unique<EmbreeDevice>();
  cv::Mat color;                       // CV_32FC3 linear, continuous
  PlaneStack stack;                    // shared with the tree's renderer; never reassigned
  const cv::Mat& index = stack.index;  // CV_8UC1 plane per pixel, continuous
  const DepthPlanes& planes = stack.planes;
  std::vector<double> diopters;
  int W = 0, H = 0, np = 0;
  double f = 0, cx0 = 0, cy0 = 0;  // focal length (px), image centre
  int margin = 0;                  // px the border rectangles reach beyond the image
  std::optional<EmbreeScene> occupancy, full_planes;
  int64_t rect_count = 0;
  double build_ms = 0;

  Impl(const RgbdScene& scene, PlaneStack plane_stack) : stack(std::move(plane_stack)) {
    Require(scene.color.type() == CV_32FC3, "the ray tracer needs a float RGB image");
    RequireStackOfSize(stack, scene.color.size(), "the ray tracer");
    Require(scene.focal_px > 0 && std::isfinite(scene.focal_px), "focal length must be positive");
    color = scene.color.isContinuous() ? scene.color : scene.color.clone();
    diopters = planes.all_diopters();
    W = color.cols;
    H = color.rows;
    np = planes.count();
    f = scene.focal_px;
    cx0 = 0.5 * (W - 1);
    cy0 = 0.5 * (H - 1);
  }

  // Eye-space corner of a cell-grid coordinate (pixel units, edges at half-integers) on plane k.
  void Vertex(float* v, double x_px, double y_px, int k) const {
    const double z = 1.0 / diopters[k];
    v[0] = static_cast<float>((x_px - cx0) * z / f);
    v[1] = static_cast<float>(-(y_px - cy0) * z / f);
    v[2] = static_cast<float>(z);
  }

  // One quad geometry of `rects` on plane k, border rectangles extended by the margin.
  EmbreeGeometry PlaneGeometry(const std::vector<CellRect>& rects, int k) const {
    EmbreeGeometry g(*device, RTC_GEOMETRY_TYPE_QUAD);
    auto* v = static_cast<float*>(
        g.NewBuffer(RTC_BUFFER_TYPE_VERTEX, RTC_FORMAT_FLOAT3, 3 * sizeof(float), 4 * rects.size()));
    auto* q = static_cast<unsigned*>(
        g.NewBuffer(RTC_BUFFER_TYPE_INDEX, RTC_FORMAT_UINT4, 4 * sizeof(unsigned), rects.size()));
    for (size_t i = 0; i < rects.size(); ++i) {
      const CellRect& r = rects[i];
      const double x0 = r.x0 == 0 ? -0.5 - margin : r.x0 - 0.5;
      const double x1 = r.x1 == W - 1 ? W - 0.5 + margin : r.x1 + 0.5;
      const double y0 = r.y0 == 0 ? -0.5 - margin : r.y0 - 0.5;
      const double y1 = r.y1 == H - 1 ? H - 0.5 + margin : r.y1 + 0.5;
      Vertex(v + 12 * i + 0, x0, y0, k);
      Vertex(v + 12 * i + 3, x1, y0, k);
      Vertex(v + 12 * i + 6, x1, y1, k);
      Vertex(v + 12 * i + 9, x0, y1, k);
      for (unsigned c = 0; c < 4; ++c) q[4 * i + c] = static_cast<unsigned>(4 * i + c);
    }
    g.Commit();
    return g;
  }

  void BuildOccupancy() {
    const auto t0 = std::chrono::steady_clock::now();
    // Robust traversal: rays that graze the shared diagonal of a quad's two
    // triangles must not slip through (cell edges are covered by the guard band).
    EmbreeScene scene(*device, RTC_SCENE_FLAG_ROBUST, RTC_BUILD_QUALITY_HIGH);
    rect_count = 0;
    for (int k = 0; k < np; ++k) {
      const std::vector<CellRect> rects = OccupancyRects(index, k);
      rect_count += static_cast<int64_t>(rects.size());
      scene.Attach(PlaneGeometry(rects, k), static_cast<unsigned>(k));
    }
    scene.Commit();
    occupancy.emplace(std::move(scene));
    full_planes.reset();  // built with the old margin
    build_ms = MsSince(t0);
  }

  void BuildFullPlanes() {
    EmbreeScene scene(*device, RTC_SCENE_FLAG_ROBUST, RTC_BUILD_QUALITY_HIGH);
    const std::vector<CellRect> all{{0, W - 1, 0, H - 1}};
    for (int k = 0; k < np; ++k) {
      EmbreeGeometry g = PlaneGeometry(all, k);
      rtcSetGeometryIntersectFilterFunction(g.get(), &Impl::OccupancyFilter);
      g.Commit();
      scene.Attach(g, static_cast<unsigned>(k));
    }
    scene.Commit();
    full_planes.emplace(std::move(scene));
  }

  // The filter of the baseline: keep a hit on plane k only where plane(q) <= k.
  static void OccupancyFilter(const RTCFilterFunctionNArguments* args) {
    const auto* ctx = reinterpret_cast<const FilterContext*>(args->context);
    for (unsigned i = 0; i < args->N; ++i) {
      if (args->valid[i] != -1) continue;
      const int k = static_cast<int>(RTCHitN_geomID(args->hit, args->N, i));
      const CellOffset c = CellAt(*ctx->ray, ctx->impl->diopters[k], ctx->impl->f);
      if (ctx->impl->index.ptr<uchar>()[ctx->impl->Clamped(ctx->cx + c.dx, ctx->cy + c.dy)] > k)
        args->valid[i] = 0;
    }
  }

  int Clamped(int x, int y) const { return std::clamp(y, 0, H - 1) * W + std::clamp(x, 0, W - 1); }

  // Largest |offset| in pixels any ray of this eye reaches on any plane
  // (core/eye.h's bound, higher orders included).
  double MaxOffsetPx(const Eye& eye) const {
    double m = 0;
    for (double d : diopters) m = std::max(m, MaxRayOffsetPx(eye, d, f));
    return m;
  }

  // The ray of output pixel (cx, cy) in eye space.
  void SetRay(const PupilRay& ray, int cx, int cy, float* org, float* dir) const {
    org[0] = static_cast<float>(ray.px);
    org[1] = static_cast<float>(ray.py);
    org[2] = 0.0f;
    dir[0] = static_cast<float>(ray.sx + (cx - cx0) / f);
    dir[1] = static_cast<float>(ray.sy - (cy - cy0) / f);
    dir[2] = 1.0f;
  }

  // The optics-model rule, given the plane `e` where Embree stopped the ray
  // (-1: no hit). `ambiguous(k)` says whether the crossing at plane k is in
  // the guard band, `cell(k)` is CellAt's offset. Returns the linear index of
  // the pixel whose colour the ray carries.
  template <class Ambiguous, class Cell>
  int Resolve(int e, int cx, int cy, Ambiguous ambiguous, Cell cell, Counters& n) const {
    const uint8_t* P = index.ptr<uint8_t>();
    auto at = [&](int k) {
      const CellOffset c = cell(k);
      return Clamped(cx + c.dx, cy + c.dy);
    };
    int t = -1;
    if (e < 0 || e >= np) {
      // Embree found nothing: cannot happen (the last plane is one rectangle
      // past every ray); walk every plane exactly rather than trust it.
      ++n.corrections;
      for (int k = 0; k < np && t < 0; ++k)
        if (P[at(k)] <= k) t = k;
    } else {
      // 1. Ambiguous planes in front of Embree's hit: CellAt may stop the ray there.
      for (int k = 0; k < e; ++k)
        if (ambiguous(k)) {
          ++n.guard_checks;
          if (P[at(k)] <= k) {
            t = k;
            ++n.corrections;
            break;
          }
        }
      // 2. An ambiguous hit plane that CellAt says is free: the ray walks on.
      if (t < 0) {
        t = e;
        if (ambiguous(e)) {
          ++n.guard_checks;
          if (P[at(e)] > e) {
            ++n.corrections;
            t = -1;
            for (int k = e + 1; k < np && t < 0; ++k)
              if (P[at(k)] <= k) t = k;
          }
        }
      }
    }
    Require(t >= 0, "internal error: a ray passed the last plane");
    // 3. Colour: a hit takes I(q); a disocclusion I of the previous plane's cell (the root's, c, for t = 0).
    const int q = at(t);
    if (P[q] == t) return q;
    return t == 0 ? cy * W + cx : at(t - 1);
  }

  // Rays from unit-disc points, with their tabulated crossings (grid) or per-ray crossings (stratified).
  struct GridTable {
    std::vector<PupilRay> rays;
    std::vector<CellOffset> cells;   // [ray * np + k]
    std::vector<uint8_t> ambiguous;  // [ray * np + k]
  };

  GridTable TabulateGrid(const std::vector<PupilRay>& rays) const {
    GridTable g{rays, {}, {}};
    g.cells.reserve(rays.size() * np);
    g.ambiguous.reserve(rays.size() * np);
    for (const PupilRay& r : rays)
      for (int k = 0; k < np; ++k) {
        g.cells.push_back(CellAt(r, diopters[k], f));
        g.ambiguous.push_back(AmbiguousAt(r, k));
      }
    return g;
  }

  bool AmbiguousAt(const PupilRay& r, int k) const {
    const double d = diopters[k];
    return NearCellEdge(f * (r.px * d + r.sx)) || NearCellEdge(-f * (r.py * d + r.sy));
  }

  int PlaneFromHit(unsigned geom_id) const {
    return geom_id == RTC_INVALID_GEOMETRY_ID ? -1 : static_cast<int>(geom_id);
  }
};

PlaneStackTracer::PlaneStackTracer(const RgbdScene& scene, int plane_count, int margin_px)
    : PlaneStackTracer(scene, MakePlaneStack(scene, plane_count), margin_px) {}

PlaneStackTracer::PlaneStackTracer(const RgbdScene& scene, PlaneStack stack, int margin_px)
    : impl_(std::make_unique<Impl>(scene, std::move(stack))) {
  Require(margin_px >= 1, "the tracer's border margin must be >= 1 px");
  impl_->margin = margin_px;
  impl_->BuildOccupancy();
}

PlaneStackTracer::~PlaneStackTracer() = default;
PlaneStackTracer::PlaneStackTracer(PlaneStackTracer&&) noexcept = default;
PlaneStackTracer& PlaneStackTracer::operator=(PlaneStackTracer&&) noexcept = default;

const DepthPlanes& PlaneStackTracer::planes() const { return impl_->planes; }
const cv::Mat& PlaneStackTracer::plane_index() const { return impl_->index; }
const PlaneStack& PlaneStackTracer::stack() const { return impl_->stack; }
int64_t PlaneStackTracer::rectangle_count() const { return impl_->rect_count; }
double PlaneStackTracer::build_ms() const { return impl_->build_ms; }

int PlaneStackTracer::EmbreeFirstPlane(const PupilRay& ray, int cx, int cy) {
  RTCIntersectContext ctx;
  rtcInitIntersectContext(&ctx);
  float org[3], dir[3];
  impl_->SetRay(ray, cx, cy, org, dir);
  RTCRayHit rh = UnhitRay(org, dir);
  rtcIntersect1(impl_->occupancy->get(), &ctx, &rh);
  impl_->device->ThrowIfError("tracing a ray");
  return impl_->PlaneFromHit(rh.hit.geomID);
}

namespace {

// kLinear: one pixel's beams through the plane stack, bilinear taps at each
// crossing, clamped to the border (the footprint gather's rule at a point).
struct LinearStack {
  const float* I;
  const uint8_t* P;
  int W, H, np;
  const std::vector<double>& diopters;
  double f;

  const std::vector<double>& merge_px;      // per plane, or empty
  const std::vector<CrossingScale>& scale;  // per plane, or empty

  // Bilinear taps at (x, y) for the planes first .. last: hit if a tap's plane
  // is among them, nearer if before them.
  void Taps(double x, double y, int first, int last, double& a, double& n, double c[3], double fc[3]) const {
    const int x0 = int(std::floor(x)), y0 = int(std::floor(y));
    const double fx = x - x0, fy = y - y0;
    a = n = 0;
    for (int ch = 0; ch < 3; ++ch) c[ch] = fc[ch] = 0;
    for (int j = 0; j < 2; ++j)
      for (int i = 0; i < 2; ++i) {
        const double w = (i ? fx : 1 - fx) * (j ? fy : 1 - fy);
        if (w == 0) continue;
        const int q = std::clamp(y0 + j, 0, H - 1) * W + std::clamp(x0 + i, 0, W - 1);
        const bool hit = P[q] >= first && P[q] <= last;
        if (hit) a += w;
        if (P[q] < first) n += w;
        for (int ch = 0; ch < 3; ++ch) {
          fc[ch] += w * I[3 * q + ch];
          if (hit) c[ch] += w * I[3 * q + ch];
        }
      }
  }

  void Beam(const PupilRay& ray, int cx, int cy, double acc[3]) const {
    double t = 1, parent[3];
    for (int ch = 0; ch < 3; ++ch) parent[ch] = I[3 * (cy * W + cx) + ch];
    auto crossing = [&](int k) {
      const double D = diopters[k], ox = f * (ray.px * D + ray.sx), oy = -f * (ray.py * D + ray.sy);
      if (scale.empty()) return std::array<double, 2>{cx + ox, cy + oy};
      return std::array<double, 2>{cx + scale[k].X(ox), cy + scale[k].Y(oy)};
    };
    for (int k = 0; k < np && t > 0;) {
      // The run of planes k .. last whose crossings stay within merge_px on each axis.
      std::array<double, 2> lo = crossing(k), hi = lo;
      int last = k;
      while (!merge_px.empty() && merge_px[k] > 0 && last + 1 < np && merge_px[last + 1] == merge_px[k]) {
        const std::array<double, 2> p = crossing(last + 1);
        if (std::max(hi[0], p[0]) - std::min(lo[0], p[0]) > merge_px[k] ||
            std::max(hi[1], p[1]) - std::min(lo[1], p[1]) > merge_px[k])
          break;
        for (int i = 0; i < 2; ++i) {
          lo[i] = std::min(lo[i], p[i]);
          hi[i] = std::max(hi[i], p[i]);
        }
        ++last;
      }
      double a, n, c[3], fc[3];
      Taps((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, k, last, a, n, c, fc);
      k = last + 1;
      for (int ch = 0; ch < 3; ++ch) {
        acc[ch] += t * (c[ch] + n * parent[ch]);
        parent[ch] = fc[ch];
      }
      t *= std::max(0.0, 1 - a - n);
    }
  }
};

}  // namespace

cv::Mat PlaneStackTracer::TraceLinear(const Eye& eye, const TraceSettings& s, cv::Rect window,
                                      TraceStats& st) {
  const Impl& m = *impl_;
  const cv::Mat source = s.mix_encoded ? LinearToSrgb(m.color) : m.color;
  Require(s.plane_merge_px.empty() || int(s.plane_merge_px.size()) == m.np,
          "the plane merge tolerances must be one per plane");
  for (double t : s.plane_merge_px)
    Require(std::isfinite(t) && t >= 0 && t <= 4096, "a plane merge tolerance must be 0 to 4096 px");
  Require(s.crossing_scale.empty() || int(s.crossing_scale.size()) == m.np,
          "the crossing scales must be one per plane");
  for (const CrossingScale& c : s.crossing_scale)
    Require(std::isfinite(c.centre_x) && std::isfinite(c.centre_y) && std::abs(c.centre_x) < 30000 &&
                std::abs(c.centre_y) < 30000 && c.scale_x >= 0 && c.scale_x <= 1 && c.scale_y >= 0 &&
                c.scale_y <= 1,
            "a crossing scale must be 0 to 1 about a finite centre");
  const LinearStack stack{source.ptr<float>(), m.index.ptr<uint8_t>(), m.W, m.H, m.np, m.diopters, m.f,
                          s.plane_merge_px,    s.crossing_scale};
  const std::vector<PupilRay> grid = s.sampling == PupilSampling::kGrid
                                         ? TraceEyeRays(eye, MakePupilGrid(s.rays).points)
                                         : std::vector<PupilRay>{};
  st.rays_per_pixel = s.sampling == PupilSampling::kGrid ? static_cast<int>(grid.size()) : s.spp;
  cv::Mat out(window.size(), CV_32FC3);
  std::atomic<int> rows_done{0};
  std::mutex progress_mutex;
  const auto t0 = std::chrono::steady_clock::now();
  tbb::parallel_for(0, window.height, [&](int oy) {
    const int cy = window.y + oy;
    for (int ox = 0; ox < window.width; ++ox) {
      const int cx = window.x + ox;
      const std::vector<PupilRay> own =
          grid.empty() ? TraceEyeRays(eye, StratifiedPupil(s.spp, s.seed, uint64_t(cy) * m.W + cx))
                       : std::vector<PupilRay>{};
      const std::vector<PupilRay>& rays = grid.empty() ? own : grid;
      double acc[3] = {0, 0, 0};
      for (const PupilRay& ray : rays) stack.Beam(ray, cx, cy, acc);
      for (int ch = 0; ch < 3; ++ch)
        out.at<cv::Vec3f>(oy, ox)[ch] = static_cast<float>(acc[ch] / rays.size());
    }
    const int done = ++rows_done;
    if (s.progress) {
      const std::lock_guard<std::mutex> lock(progress_mutex);
      s.progress(done, window.height);
    }
  });
  st.trace_ms = MsSince(t0);
  st.rays = int64_t(window.area()) * st.rays_per_pixel;
  st.rays_per_s = st.trace_ms > 0 ? st.rays / (st.trace_ms * 1e-3) : 0;
  return s.mix_encoded ? SrgbToLinear(out) : out;
}

namespace {

// One Trace call's rows: the pupil rays of each pixel, Embree's queries and
// the rule's colour, summed per pixel in a fixed order.
struct RowTracer {
  PlaneStackTracer::Impl& m;
  const Eye& eye;
  const TraceSettings& s;
  const cv::Rect window;
  const PlaneStackTracer::Impl::GridTable& grid;
  const float* I;
  const double weight;
  const int rays_per_pixel;
  cv::Mat& out;

  // Rays of one output pixel: the shared grid, or its own stratified samples.
  const std::vector<PupilRay>& PixelRays(int cx, int cy, std::vector<PupilRay>& buffer) const {
    if (s.sampling == PupilSampling::kGrid) return grid.rays;
    buffer =
        TraceEyeRays(eye, InStratumOrder(StratifiedPupil(s.spp, s.seed, uint64_t(cy) * m.W + cx), s.spp));
    return buffer;
  }
  // The cell ray i of pixel (cx, cy) takes its colour from, given Embree's hit plane e.
  int Source(int e, int cx, int cy, const PupilRay& ray, int i, Counters& n) const {
    if (s.sampling == PupilSampling::kGrid) {
      const CellOffset* cells = &grid.cells[size_t(i) * m.np];
      const uint8_t* amb = &grid.ambiguous[size_t(i) * m.np];
      return m.Resolve(
          e, cx, cy, [&](int k) { return amb[k] != 0; }, [&](int k) { return cells[k]; }, n);
    }
    return m.Resolve(
        e, cx, cy, [&](int k) { return m.AmbiguousAt(ray, k); },
        [&](int k) { return CellAt(ray, m.diopters[k], m.f); }, n);
  }

  void Row(int oy, Counters& n) const {
    if (s.method == TraceMethod::kPacket16) {
      for (int bx = 0; bx < window.width; bx += kPacket) PacketOf16(oy, bx, n);
    } else {
      std::vector<PupilRay> buffer;
      for (int ox = 0; ox < window.width; ++ox) SinglePixel(oy, ox, buffer, n);
    }
  }

  static constexpr int kPacket = 16;

  // 16 adjacent pixels of a row, one pupil sample at a time, in one rtcIntersect16.
  void PacketOf16(int oy, int bx, Counters& n) const {
    const int cy = window.y + oy, lanes = std::min(kPacket, window.width - bx);
    std::vector<PupilRay> buffers[kPacket];
    const std::vector<PupilRay>* lane_rays[kPacket];
    double acc[kPacket][3] = {};
    for (int l = 0; l < lanes; ++l) lane_rays[l] = &PixelRays(window.x + bx + l, cy, buffers[l]);
    alignas(64) int valid[kPacket];
    for (int l = 0; l < kPacket; ++l) valid[l] = l < lanes ? -1 : 0;
    RTCIntersectContext ctx;
    rtcInitIntersectContext(&ctx);
    ctx.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
    for (int i = 0; i < rays_per_pixel; ++i) {
      alignas(64) RTCRayHit16 rh;
      for (int l = 0; l < kPacket; ++l) {
        const int cx = window.x + bx + std::min(l, lanes - 1);
        float org[3], dir[3];
        m.SetRay((*lane_rays[std::min(l, lanes - 1)])[i], cx, cy, org, dir);
        rh.ray.org_x[l] = org[0];
        rh.ray.org_y[l] = org[1];
        rh.ray.org_z[l] = org[2];
        rh.ray.dir_x[l] = dir[0];
        rh.ray.dir_y[l] = dir[1];
        rh.ray.dir_z[l] = dir[2];
        rh.ray.tnear[l] = 0.0f;
        rh.ray.tfar[l] = std::numeric_limits<float>::infinity();
        rh.ray.time[l] = 0.0f;
        rh.ray.mask[l] = 0xffffffffu;
        rh.ray.id[l] = static_cast<unsigned>(l);
        rh.ray.flags[l] = 0;
        rh.hit.geomID[l] = RTC_INVALID_GEOMETRY_ID;
        rh.hit.instID[0][l] = RTC_INVALID_GEOMETRY_ID;
      }
      rtcIntersect16(valid, m.occupancy->get(), &ctx, &rh);
      for (int l = 0; l < lanes; ++l) {
        const int src =
            3 * Source(m.PlaneFromHit(rh.hit.geomID[l]), window.x + bx + l, cy, (*lane_rays[l])[i], i, n);
        for (int ch = 0; ch < 3; ++ch) acc[l][ch] += I[src + ch];
      }
    }
    float* o = out.ptr<float>(oy);
    for (int l = 0; l < lanes; ++l)
      for (int ch = 0; ch < 3; ++ch) o[3 * (bx + l) + ch] = static_cast<float>(acc[l][ch] * weight);
  }

  // One pixel with rtcIntersect1: the occupancy geometry, or the baseline's full planes with the filter.
  void SinglePixel(int oy, int ox, std::vector<PupilRay>& buffer, Counters& n) const {
    const int cx = window.x + ox, cy = window.y + oy;
    const std::vector<PupilRay>& rays = PixelRays(cx, cy, buffer);
    double acc[3] = {};
    for (int i = 0; i < static_cast<int>(rays.size()); ++i) {
      FilterContext fc;
      rtcInitIntersectContext(&fc.base);
      fc.impl = &m;
      fc.ray = &rays[i];
      fc.cx = cx;
      fc.cy = cy;
      float org[3], dir[3];
      m.SetRay(rays[i], cx, cy, org, dir);
      RTCRayHit rh = UnhitRay(org, dir);
      int src;
      if (s.method == TraceMethod::kFilterFunction) {
        rtcIntersect1(m.full_planes->get(), &fc.base, &rh);
        // The filter decided occupancy with CellAt: the plane is exact, no guard band.
        src = m.Resolve(
            m.PlaneFromHit(rh.hit.geomID), cx, cy, [](int) { return false; },
            [&](int k) { return CellAt(rays[i], m.diopters[k], m.f); }, n);
      } else {
        rtcIntersect1(m.occupancy->get(), &fc.base, &rh);
        src = Source(m.PlaneFromHit(rh.hit.geomID), cx, cy, rays[i], i, n);
      }
      for (int ch = 0; ch < 3; ++ch) acc[ch] += I[3 * src + ch];
    }
    float* o = out.ptr<float>(oy);
    for (int ch = 0; ch < 3; ++ch) o[3 * ox + ch] = static_cast<float>(acc[ch] * weight);
  }
};

}  // namespace

cv::Mat PlaneStackTracer::Trace(const Eye& eye, const TraceSettings& s, TraceStats* stats) {
  Impl& m = *impl_;
  ValidateEye(eye);
  Require(
      s.planes == m.np || (s.planes >= 1 && m.planes.count() == 1),
      "the tracer was built for " + std::to_string(m.np) + " planes, asked for " + std::to_string(s.planes));
  const cv::Rect full(0, 0, m.W, m.H);
  const cv::Rect window = s.window.empty() ? full : s.window;
  Require((window & full) == window, "the crop window lies outside the image");
  TraceStats st;

  // 1. The pupil rays: the tree's grid, or per-pixel stratified samples.
  Impl::GridTable grid;
  if (s.sampling == PupilSampling::kGrid) {
    Require(s.rays >= 1, "the pupil ray count must be >= 1, got " + std::to_string(s.rays));
    grid = m.TabulateGrid(TraceEyeRays(eye, MakePupilGrid(s.rays).points));
    st.rays_per_pixel = static_cast<int>(grid.rays.size());
  } else {
    Require(s.spp >= 1, "the samples per pixel must be >= 1, got " + std::to_string(s.spp));
    st.rays_per_pixel = s.spp;
  }
  Require(
      s.reconstruction == Reconstruction::kLinear || (s.plane_merge_px.empty() && s.crossing_scale.empty()),
      "plane merge tolerances and crossing scales apply to the linear reconstruction");
  if (s.reconstruction == Reconstruction::kLinear) {
    cv::Mat image = TraceLinear(eye, s, window, st);
    if (stats) *stats = st;
    return image;
  }
  // 2. Border rectangles must reach past every ray's crossing (the clamp).
  const double reach = m.MaxOffsetPx(eye) + 2;
  Require(reach < 30000, "blur too large: rays reach " + std::to_string(reach) + " px beyond a pixel");
  if (reach > m.margin) {
    m.margin = static_cast<int>(std::ceil(reach)) * 2;
    m.BuildOccupancy();
    st.build_ms = m.build_ms;
  }
  if (s.method == TraceMethod::kFilterFunction && !m.full_planes) m.BuildFullPlanes();

  // 3. Trace the rows in parallel; each pixel sums its rays in a fixed order.
  const cv::Mat source = s.mix_encoded ? LinearToSrgb(m.color) : m.color;
  cv::Mat out(window.size(), CV_32FC3);
  const RowTracer rows{
      m, eye, s, window, grid, source.ptr<float>(), 1.0 / st.rays_per_pixel, st.rays_per_pixel, out};
  std::atomic<int64_t> checks{0}, corrections{0};
  std::atomic<int> rows_done{0};
  std::mutex progress_mutex;
  const auto t0 = std::chrono::steady_clock::now();
  tbb::parallel_for(tbb::blocked_range<int>(0, window.height, 1), [&](const tbb::blocked_range<int>& range) {
    Counters n;
    for (int oy = range.begin(); oy != range.end(); ++oy) {
      rows.Row(oy, n);
      const int done = ++rows_done;
      if (s.progress) {
        const std::lock_guard<std::mutex> lock(progress_mutex);
        s.progress(done, window.height);
      }
    }
    checks += n.guard_checks;
    corrections += n.corrections;
  });
  st.trace_ms = MsSince(t0);
  m.device->ThrowIfError("tracing rays");

  st.rays = int64_t(window.area()) * st.rays_per_pixel;
  st.rays_per_s = st.trace_ms > 0 ? st.rays / (st.trace_ms * 1e-3) : 0;
  st.guard_checks = checks;
  st.corrections = corrections;
  if (stats) *stats = st;
  return s.mix_encoded ? SrgbToLinear(out) : out;
}

}  // namespace lgtsim
