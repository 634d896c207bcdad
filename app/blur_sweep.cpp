#include "app/blur_sweep.h"
#include "app/messages.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>

#include <opencv2/imgproc.hpp>

#include "core/error.h"
#include "core/statistics.h"
#include "core/text_io.h"
#include "lgt/layered_convolution.h"
#include "lgt/model_budget.h"
#include "lgt/render.h"
#include "raytrace/plane_stack_tracer.h"
#include "validate/metrics.h"

namespace lgtsim::cli {

namespace {

using Clock = std::chrono::steady_clock;
double Ms(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

template <class F>
double MedianMs(int runs, F&& f) {
  std::vector<double> t;
  for (int i = 0; i < runs; ++i) {
    const auto t0 = Clock::now();
    f();
    t.push_back(Ms(t0));
  }
  return Median(t);
}

// The scored window: the `side` x `side` window (clipped to the image) whose
// depth-edge band holds the most pixels, on a coarse grid of candidates.
cv::Rect EdgeWindow(const cv::Mat& band, int side) {
  side = std::min({side, band.cols, band.rows});
  cv::Rect best(0, 0, side, side);
  int most = -1;
  for (int y = 0; y + side <= band.rows; y += side / 4)
    for (int x = 0; x + side <= band.cols; x += side / 4) {
      const int n = cv::countNonZero(band(cv::Rect(x, y, side, side)));
      if (n > most) {
        most = n;
        best = {x, y, side, side};
      }
    }
  return best;
}

// Pixels within `radius` of a jump of at least two planes between neighbours.
cv::Mat DepthEdgeBand(const cv::Mat& index, int radius) {
  cv::Mat lo, hi, jump;
  cv::erode(index, lo, cv::Mat());
  cv::dilate(index, hi, cv::Mat());
  cv::compare(hi - lo, 2, jump, cv::CMP_GE);
  cv::Mat band;
  cv::dilate(jump, band, cv::getStructuringElement(cv::MORPH_RECT, {2 * radius + 1, 2 * radius + 1}));
  return band;
}

struct Score {
  double ssim, psnr, band_ssim, band_psnr;
};

// SSIM and PSNR overall and over the band (both 8-bit sRGB, the window's size).
Score ScoreWindow(const cv::Mat& reference, const cv::Mat& image, const cv::Mat& band) {
  CompareOptions o;
  o.want_map = true;
  const ImageComparison c = Compare(reference, image, o);
  double ssim = 0, se = 0;
  int n = 0;
  const int b = kSsimBorder;
  for (int y = b; y < band.rows - b; ++y)
    for (int x = b; x < band.cols - b; ++x) {
      if (!band.at<uint8_t>(y, x)) continue;
      const cv::Vec3d m = c.ssim_map.at<cv::Vec3d>(y, x);
      ssim += (m[0] + m[1] + m[2]) / 3;
      const cv::Vec3b p = reference.at<cv::Vec3b>(y, x), q = image.at<cv::Vec3b>(y, x);
      for (int ch = 0; ch < 3; ++ch) se += std::pow(double(p[ch]) - q[ch], 2);
      ++n;
    }
  const double mse = n ? se / (3.0 * n) : 0;
  return {c.ssim, c.psnr, n ? ssim / n : 1.0, mse > 0 ? 10 * std::log10(255.0 * 255.0 / mse) : INFINITY};
}

nlohmann::json ToJson(const Score& s, double ms) {
  return {{"ms", ms},
          {"ssim", s.ssim},
          {"psnr", JsonNumber(s.psnr)},
          {"band_ssim", s.band_ssim},
          {"band_psnr", JsonNumber(s.band_psnr)}};
}

struct Point {
  const RgbdScene& scene;
  const Eye& eye;
  const cv::Rect window;
  const cv::Mat& band;       // window-sized
  const cv::Mat& reference;  // window-sized 8-bit: converged nearest-cell trace (the tree's model)
  const cv::Mat& linear;     // the same with linear reconstruction
  const cv::Mat&
      matched;  // and the default's spread match: the footprint gather's model (trace --match-spread)
  const BlurSweepOptions& o;
};

nlohmann::json Gathers(const Point& p, const PlaneStack& stack, double* default_ssim, double* default_ms) {
  nlohmann::json out;
  auto score = [&](const cv::Mat& img) {
    return ScoreWindow(p.reference, EncodeEightBit(img(p.window)), p.band);
  };
  RenderSettings fp;
  fp.planes = p.o.planes;
  RenderResult r;
  const double fp_ms = MedianMs(p.o.runs, [&] { r = Render(p.scene, p.eye, fp); });
  const cv::Mat image = EncodeEightBit(r.image(p.window));
  const Score fs = ScoreWindow(p.matched, image, p.band);
  out["footprint"] = ToJson(fs, fp_ms);
  out["footprint"]["against_linear"] = ToJson(ScoreWindow(p.linear, image, p.band), fp_ms);
  out["footprint"]["against_nearest"] = ToJson(score(r.image), fp_ms);
  out["footprint"]["gather_ms"] = r.gather_ms;
  out["footprint"]["rays"] = r.ray_count;
  *default_ssim = fs.ssim;
  *default_ms = fp_ms;
  RenderSettings tree = TreeSettings();
  tree.planes = p.o.planes;
  const double tree_ms = MedianMs(p.o.runs, [&] { r = Render(p.scene, p.eye, tree); });
  out["tree_317"] = ToJson(score(r.image), tree_ms);
  out["tree_317"]["nodes"] = r.tree.node_count();
  // --rays auto: timed on the window and scaled to the frame (the gather's
  // cost per pixel does not depend on where the pixel is, once rays no
  // longer share cells), as a full frame can take minutes at 100 px.
  const ModelChoice c = ChooseModel(p.scene.depth_m, p.eye, p.scene.focal_px);
  tree.rays = c.rays;
  tree.window = p.window;
  r = Render(p.scene, p.eye, tree);
  const double scale = double(p.scene.width()) * p.scene.height() / p.window.area();
  const cv::Mat auto_img = r.image;
  Score as = ScoreWindow(p.reference, EncodeEightBit(auto_img), p.band);
  out["tree_auto"] = ToJson(as, r.build_ms + r.gather_ms * scale);
  out["tree_auto"]["rays"] = r.ray_count;
  out["tree_auto"]["timed_on_window"] = true;
  // Layered convolution, with the same ray count's kernels (its PSFs).
  const PupilGrid grid = MakePupilGrid(std::min(c.rays, 20000));
  cv::Mat layered;
  const double lc_ms =
      MedianMs(1, [&] { layered = RenderLayered(p.scene.color, stack, p.eye, grid, p.scene.focal_px); });
  out["layered"] = ToJson(score(layered), lc_ms);
  return out;
}

nlohmann::json Tracer(const Point& p, PlaneStackTracer& tracer, double default_ssim, double default_ms) {
  TraceSettings t;
  t.planes = p.o.planes;
  t.spp = 1;
  t.seed = p.o.seed;
  TraceStats st;
  tracer.Trace(p.eye, t, &st);  // full frame, 1 spp: the unit of time
  const double ms_per_spp = st.trace_ms;
  t.window = p.window;
  auto trace_score = [&](int spp) {
    t.spp = spp;
    return ScoreWindow(p.reference, EncodeEightBit(tracer.Trace(p.eye, t)), p.band);
  };
  const double equal_spp = default_ms / ms_per_spp;
  const int spp_equal_time = std::max(1, int(std::floor(equal_spp)));
  nlohmann::json out;
  out["one_spp_ms"] = ms_per_spp;
  out["equal_time"] = ToJson(trace_score(spp_equal_time), ms_per_spp * spp_equal_time);
  out["equal_time"]["spp"] = spp_equal_time;
  out["equal_time"]["spp_exact"] = equal_spp;
  int spp = 1;
  Score s = trace_score(spp);
  while (s.ssim < default_ssim && spp < p.o.max_equal_quality_spp) s = trace_score(spp *= 2);
  out["equal_quality"] = ToJson(s, ms_per_spp * spp);
  out["equal_quality"]["spp"] = spp;
  out["equal_quality"]["reached"] = s.ssim >= default_ssim;
  out["equal_quality"]["time_over_default"] = ms_per_spp * spp / default_ms;
  return out;
}

nlohmann::json SweepPoint(const RgbdScene& s, PlaneStackTracer& tracer, double blur,
                          const BlurSweepOptions& o) {
  const DepthPlanes& planes = tracer.planes();
  const double d_far = planes.diopters(planes.count() - 1), fA = s.focal_px * o.pupil_mm * 1e-3;
  Eye e;
  e.pupil_mm = o.pupil_mm;
  e.refraction.sphere_D = d_far + blur / fA;  // the far plane blurs by `blur`, the nearest by less
  const cv::Mat band_full = DepthEdgeBand(tracer.plane_index(), o.edge_band_px);
  const cv::Rect win = EdgeWindow(band_full, o.window);
  const cv::Mat band = band_full(win);
  TraceSettings ref;
  ref.planes = o.planes;
  ref.spp = o.reference_spp;
  ref.seed = o.seed + 1000;
  ref.window = win;
  Info("blur sweep: %dx%d, %.0f px (S = %.3f D): %d-spp reference on %d,%d,%d,%d...\n", s.width(), s.height(),
       blur, e.refraction.sphere_D, o.reference_spp, win.x, win.y, win.width, win.height);
  const cv::Mat reference = EncodeEightBit(tracer.Trace(e, ref));
  ref.reconstruction = Reconstruction::kLinear;
  const cv::Mat linear = EncodeEightBit(tracer.Trace(e, ref));
  // The default's model without its approximations (plane groups, boxes):
  // the linear trace with the spread match of the rays Render builds.
  ref.crossing_scale = FootprintRaysFor(e, planes, s.focal_px, 0, kPlaneMergePx).crossing_scale;
  const cv::Mat matched = EncodeEightBit(tracer.Trace(e, ref));
  const Point p{s, e, win, band, reference, linear, matched, o};
  double default_ssim = 0, default_ms = 0;
  nlohmann::json out = Gathers(p, tracer.stack(), &default_ssim, &default_ms);
  out["raytrace"] = Tracer(p, tracer, default_ssim, default_ms);
  out["blur_px"] = blur;
  out["sphere_D"] = e.refraction.sphere_D;
  out["window"] = {win.x, win.y, win.width, win.height};
  out["band_pixels"] = cv::countNonZero(band);
  return out;
}

}  // namespace

nlohmann::json BlurSweep(const RgbdScene& base, const BlurSweepOptions& o) {
  nlohmann::json sizes = nlohmann::json::array();
  for (int f : o.sizes) {
    const RgbdScene s = Upscale(base, f);
    PlaneStackTracer tracer(s, o.planes);
    nlohmann::json points = nlohmann::json::array();
    for (double b : o.blurs_px) points.push_back(SweepPoint(s, tracer, b, o));
    sizes.push_back({{"width", s.width()}, {"height", s.height()}, {"upscale", f}, {"points", points}});
  }
  return {{"pupil_mm", o.pupil_mm},
          {"planes", o.planes},
          {"reference_spp", o.reference_spp},
          {"edge_band_px", o.edge_band_px},
          {"sizes", sizes}};
}

void PrintBlurSweep(const nlohmann::json& sweep) {
  auto num = [](const nlohmann::json& v) { return v.is_string() ? INFINITY : v.get<double>(); };
  for (const auto& size : sweep["sizes"]) {
    std::printf(
        "\n%dx%d, %d planes; SSIM / PSNR (dB) against %d-spp stratified traces of each method's own model "
        "on windows (against an independent thin lens: tests/reference/score_suite.py); band = within "
        "%d px of depth edges\n",
        size["width"].get<int>(), size["height"].get<int>(), sweep["planes"].get<int>(),
        sweep["reference_spp"].get<int>(), sweep["edge_band_px"].get<int>());
    std::printf("%8s %-22s %10s %8s %8s %9s %9s\n", "blur px", "method", "ms/frame", "SSIM", "PSNR",
                "band SSIM", "band PSNR");
    for (const auto& p : size["points"]) {
      auto row = [&](const char* name, const nlohmann::json& m) {
        std::printf("%8.0f %-22s %10.1f %8.4f %8.2f %9.4f %9.2f\n", p["blur_px"].get<double>(), name,
                    m["ms"].get<double>(), m["ssim"].get<double>(), num(m["psnr"]),
                    m["band_ssim"].get<double>(), num(m["band_psnr"]));
      };
      row("footprint (default)", p["footprint"]);
      row("tree, 317 rays", p["tree_317"]);
      row(("tree, auto " + std::to_string(p["tree_auto"]["rays"].get<int>())).c_str(), p["tree_auto"]);
      row("layered convolution", p["layered"]);
      const auto& rt = p["raytrace"];
      row(("trace equal time " + std::to_string(rt["equal_time"]["spp"].get<int>())).c_str(),
          rt["equal_time"]);
      row(("trace equal SSIM " + std::to_string(rt["equal_quality"]["spp"].get<int>())).c_str(),
          rt["equal_quality"]);
      std::printf(
          "%8s default = %.3f of the 1-spp trace (%.1f ms); equal SSIM costs the trace %.1fx the default's "
          "time\n",
          "", p["footprint"]["ms"].get<double>() / rt["one_spp_ms"].get<double>(),
          rt["one_spp_ms"].get<double>(), rt["equal_quality"]["time_over_default"].get<double>());
    }
  }
}

}  // namespace lgtsim::cli
