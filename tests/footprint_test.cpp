// The footprint gather (lgt/footprint_gather.h): clean discs at any blur,
// sub-pixel blur, exact identities (in focus, uniform images, kernels, crops,
// threads, border band), and convergence to the stratified ray tracer.
#include <gtest/gtest.h>

#include <tbb/global_control.h>
#include <cstdio>

#include <cmath>
#include <random>
#include <utility>
#include <vector>

#include "core/error.h"
#include "core/scene.h"
#include "lgt/footprint_gather.h"
#include "lgt/point_spread.h"
#include "lgt/render.h"
#include "psf_moments.h"
#include "raytrace/plane_stack_tracer.h"
#include "test_util.h"
#include "validate/metrics.h"

namespace lgtsim {
namespace {

using testing::MeasureSpread;

// The exact image of one pixel through a disc of diameter b, as the footprint
// gather defines it: the disc convolved with the linear-interpolation tent,
// sampled at pixel centres (a fine lattice of disc points, each splatted with
// bilinear weights).
cv::Mat IdealDisc(double b, int size) {
  cv::Mat out = cv::Mat::zeros(size, size, CV_64FC1);
  const int n = 600;
  const double c = size / 2;
  double total = 0;
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const double x = (i + 0.5) / n * 2 - 1, y = (j + 0.5) / n * 2 - 1;
      if (x * x + y * y > 1) continue;
      const double px = c + x * b / 2, py = c + y * b / 2;
      const int x0 = int(std::floor(px)), y0 = int(std::floor(py));
      const double fx = px - x0, fy = py - y0;
      out.at<double>(y0, x0) += (1 - fx) * (1 - fy);
      out.at<double>(y0, x0 + 1) += fx * (1 - fy);
      out.at<double>(y0 + 1, x0) += (1 - fx) * fy;
      out.at<double>(y0 + 1, x0 + 1) += fx * fy;
      total += 1;
    }
  cv::Mat f;
  out.convertTo(f, CV_32F, 1.0 / total);
  return f;
}

// Coefficient of variation (std / mean) inside 0.7 of the radius.
double InnerVariation(const cv::Mat& psf, double radius) {
  const double c = psf.rows / 2;
  double m = 0, m2 = 0;
  int n = 0;
  for (int r = 0; r < psf.rows; ++r)
    for (int k = 0; k < psf.cols; ++k)
      if (std::hypot(k - c, r - c) <= 0.7 * radius) {
        const double v = psf.at<float>(r, k);
        m += v;
        m2 += v * v;
        ++n;
      }
  m /= n;
  return std::sqrt(std::max(0.0, m2 / n - m * m)) / m;
}

Eye Myope(double S, double pupil_mm = 4) {
  Eye e;
  e.refraction = {S, 0, 0};
  e.pupil_mm = pupil_mm;
  return e;
}

TEST(FootprintPsf, UniformDiscAtAnyBlur) {
  // f = 1000 px, 4 mm pupil, relaxed 1 D myope; the point at 1 + b / 4 D.
  // Tolerances: moment diameter within 2 % of the disc's, b = f_px A |dD|
  // (the target: level-0 planes scale their beams so that the
  // interpolation's own spread is not added, MatchAxisSpread; the rim's
  // clipped cells keep it ~1.5 % wide); coefficient of variation under 0.05
  // inside 0.7 R where that region holds at least ~30 pixels (b >= 10);
  // total-variation distance under 0.08 to the disc splatted bilinearly
  // from b >= 5 px: the rim is smeared over about one pyramid texel
  // (2^L ~ b / 12 px) and the pupil rim's cells are boxes (measured 0.008 at
  // 2 px to 0.060 at 100 px before the spread matching). Below 5 px that
  // reference carries the tent's spread, which the matching removes on purpose
  // (docs/model-choices.md), so it is no reference there.
  for (double b : {2.0, 3.0, 5.0, 10.0, 30.0, 100.0}) {
    const Eye e = Myope(1.0);
    const double D = 1.0 + b / (1000 * 4e-3);
    const cv::Mat psf = RenderFootprintPointSpread(e, 0, D, 1000);
    const testing::Moments m = MeasureSpread(psf);
    EXPECT_NEAR(m.sum, 1.0, 1e-4) << b;
    const double expected = b;
    EXPECT_NEAR(m.mean_diameter / expected, 1.0, 0.02)
        << "blur " << b << " px: moment diameter " << m.mean_diameter;
    if (b >= 10) {
      EXPECT_LE(InnerVariation(psf, b / 2), 0.05) << b;
    }
    if (b >= 5) {
      const double tv = cv::norm(psf, IdealDisc(b, psf.rows), cv::NORM_L1) / 2;
      EXPECT_LE(tv, 0.08) << "blur " << b << " px";
    }
  }
}

TEST(FootprintPsf, TreeLatticeShowsTheCrossTheFootprintRemoves) {
  // The demo's PSF (S = 3 D, point at 0.5 D, f = 995 px: a 10 px disc): the
  // paper's 317-ray tree has a coefficient of variation of about 0.24 inside
  // 0.7 R; the footprint gather stays under 0.05.
  const Eye e = Myope(3.0);
  const double b = 995 * 4e-3 * 2.5;
  const cv::Mat tree = RenderPointSpread(e, MakePupilGrid(314), 0.5, 995, 31);
  const cv::Mat fp = RenderFootprintPointSpread(e, 0, 0.5, 995, 31);
  EXPECT_GT(InnerVariation(tree, b / 2), 0.15);
  EXPECT_LT(InnerVariation(fp, b / 2), 0.05);
}

TEST(FootprintPsf, EllipseHasTheMeridians) {
  // S = 1, C = 2 at display axis 30: a point at 1 + 6/4 D has blur diameters
  // f A |D - S| = 6 px along 30 degrees and f A |D - S - C| = 2 px across,
  // convolved with the tent. Major axis within 3 %, orientation within 2
  // degrees; the minor axis within 9 %: footprints are boxes along the
  // display axes, so an oblique ellipse's narrow side is widened by about a
  // cell (+4.8 % with the default lattice of radius 4 on the decimated
  // pyramid), and on level 1 the samples' 2 px boxes and their
  // interpolation add about 0.7 px^2 in every direction, which the spread
  // match (per display axis) cannot take out of an oblique minor axis:
  // +8.1 % measured since the levels are not decimated.
  Eye e;
  e.refraction = {1, 2, 30};
  const double f = 4000, D = 1 + 24.0 / (f * 4e-3);
  const cv::Mat psf = RenderFootprintPointSpread(e, 0, D, f);
  const testing::Moments m = MeasureSpread(psf);
  EXPECT_NEAR(m.major_diameter / (4 * std::sqrt(24.0 * 24 / 16 + 1.0 / 6)), 1.0, 0.03);
  EXPECT_NEAR(m.minor_diameter / (4 * std::sqrt(8.0 * 8 / 16 + 1.0 / 6)), 1.0, 0.09);
  EXPECT_NEAR(m.major_angle_deg, 30, 2);
}

RgbdScene NoiseScene(int w, int h, double depth_m, double focal_px, uint32_t seed) {
  RgbdScene s;
  s.color.create(h, w, CV_32FC3);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(0, 1);
  for (int r = 0; r < h; ++r)
    for (int c = 0; c < w; ++c) s.color.at<cv::Vec3f>(r, c) = {u(rng), u(rng), u(rng)};
  s.depth_m = cv::Mat(h, w, CV_32FC1, cv::Scalar(depth_m));
  s.focal_px = focal_px;
  return s;
}

TEST(FootprintRender, PointLightIsAUniformDisc) {
  // A white pixel on a black plane at 1 m, through a 4 D myope with a 4 mm
  // pupil at f = 2000 px: a 24 px disc, as in FootprintPsf.
  RgbdScene s;
  s.color = cv::Mat::zeros(81, 81, CV_32FC3);
  s.color.at<cv::Vec3f>(40, 40) = {1, 1, 1};
  s.depth_m = cv::Mat(81, 81, CV_32FC1, cv::Scalar(1.0));
  s.focal_px = 2000;
  const RenderResult r = Render(s, Myope(4.0), {});
  cv::Mat psf;
  cv::extractChannel(r.image, psf, 0);
  const testing::Moments m = MeasureSpread(psf);
  EXPECT_NEAR(m.mean_diameter / (4 * std::sqrt(24.0 * 24 / 16 + 1.0 / 6)), 1.0, 0.02);
  EXPECT_LE(InnerVariation(psf, 12), 0.05);
}

TEST(FootprintRender, SubPixelBlurChangesTheImageAndFocusKeepsIt) {
  // A random texture at 1 m, f = 250 px, 4 mm pupil: defocus of 0.5 or 1 px
  // must change pixels (by > 0.01 somewhere), an eye in focus must not
  // (exact to float rounding of the tent weights, 1e-6).
  const RgbdScene s = NoiseScene(64, 48, 1.0, 250, 7);
  const cv::Mat in_focus = Render(s, Myope(1.0), {}).image;
  EXPECT_LT(testing::MaxAbsDiff(in_focus, s.color), 1e-6);
  for (double blur : {0.5, 1.0}) {
    const cv::Mat blurred = Render(s, Myope(1.0 + blur / (250 * 4e-3)), {}).image;
    EXPECT_GT(testing::MaxAbsDiff(blurred, s.color), 0.01) << blur;
  }
  // The paper's tree rounds a 0.8 px blur away.
  EXPECT_EQ(testing::MaxAbsDiff(Render(s, Myope(1.0 + 0.8 / (250 * 4e-3)), TreeSettings()).image, s.color),
            0);
}

RgbdScene Motorcycle() { return LoadMiddlebury(testing::MotorcycleDir()); }

TEST(FootprintRender, UniformColourStaysUniform) {
  // Every beam's weights sum to 1 and the disocclusion rule only moves
  // weight, so a uniform image stays uniform over Motorcycle's depth edges
  // (1e-5: float sums of up to ~10^4 terms).
  RgbdScene s = Motorcycle();
  s.color.setTo(cv::Scalar(0.25, 0.5, 0.75));
  for (double S : {3.0, 24.0}) {
    RenderSettings rs;
    rs.window = {300, 200, 96, 64};
    const cv::Mat out = Render(s, Myope(S), rs).image;
    cv::Mat expected(out.size(), CV_32FC3, cv::Scalar(0.25, 0.5, 0.75));
    EXPECT_LT(testing::MaxAbsDiff(out, expected), 1e-5) << S;
  }
}

TEST(FootprintRender, Avx512KernelEqualsPortable) {
  // The AVX-512 kernel gives the portable kernel's pixels bit for bit (S = 3:
  // level-0 footprints; S = 24: pyramid levels up to 4). It can only run on
  // a CPU with AVX-512 (checked at run time); elsewhere the dispatcher never
  // picks it, and the test says it was skipped.
  if (!FootprintKernelAvailable(FootprintKernel::kAvx512)) GTEST_SKIP() << "this CPU has no AVX-512";
  const RgbdScene s = Motorcycle();
  const PlaneStack stack = MakePlaneStack(s, 14);
  for (double S : {3.0, 24.0}) {
    const FootprintRays rays = MakeFootprintRays(Myope(S), S > 10 ? 5 : 4, stack.planes, s.focal_px);
    const PlanePyramid pyr(s.color, stack, rays.max_level(), FootprintPad(rays));
    const cv::Rect crop(5, 200, 77, 40);
    const cv::Mat portable = GatherFootprints(rays, s.color, stack, pyr, crop, FootprintKernel::kPortable);
    const cv::Mat avx = GatherFootprints(rays, s.color, stack, pyr, crop, FootprintKernel::kAvx512);
    EXPECT_EQ(testing::MaxAbsDiff(portable, avx), 0) << S;
  }
}

TEST(FootprintRender, CropsAndThreadsAgreeBitForBit) {
  // The portable kernel (8-lane slices) and its 16-lane slices (the AVX-512
  // build's width, checkable on any CPU), a crop against the full frame, and
  // 1 against 2 threads give identical pixels (S = 3: level-0 footprints;
  // S = 6: level 1, whose summed kernels go per lane phase; S = 24: pyramid
  // levels up to 4).
  const RgbdScene s = Motorcycle();
  const PlaneStack stack = MakePlaneStack(s, 14);
  for (double S : {3.0, 6.0, 24.0}) {
    const FootprintRays rays = MakeFootprintRays(Myope(S), S > 10 ? 5 : 4, stack.planes, s.focal_px);
    const PlanePyramid pyr(s.color, stack, rays.max_level(), FootprintPad(rays));
    const cv::Rect crop(5, 200, 77, 40), sub(21, 7, 33, 20);
    const cv::Mat portable = GatherFootprints(rays, s.color, stack, pyr, crop, FootprintKernel::kPortable);
    const cv::Mat wide = GatherFootprints(rays, s.color, stack, pyr, crop, FootprintKernel::kPortable16);
    EXPECT_EQ(testing::MaxAbsDiff(portable, wide), 0) << S;
    const cv::Mat inner = GatherFootprints(rays, s.color, stack, pyr, sub + crop.tl());
    EXPECT_EQ(testing::MaxAbsDiff(portable(sub), inner), 0) << S;
    cv::Mat one;
    {
      tbb::global_control limit(tbb::global_control::max_allowed_parallelism, 1);
      one = GatherFootprints(rays, s.color, stack, pyr, crop);
    }
    EXPECT_EQ(testing::MaxAbsDiff(portable, one), 0) << S;
  }
}

TEST(FootprintRender, BorderRuleChangesOnlyTheBand) {
  // Clamp and mirror differ, and only within border_band_px of the edges.
  const RgbdScene s = NoiseScene(120, 90, 1.0, 500, 3);
  RenderSettings clamp, mirror;
  mirror.border = BorderRule::kMirror;
  const RenderResult a = Render(s, Myope(1.0 + 12.0 / (500 * 4e-3)), clamp);
  const RenderResult b = Render(s, Myope(1.0 + 12.0 / (500 * 4e-3)), mirror);
  const int band = a.border_band_px;
  ASSERT_GT(band, 6);
  ASSERT_LT(2 * band, 90);
  EXPECT_GT(testing::MaxAbsDiff(a.image, b.image), 1e-3);
  const cv::Rect inner(band, band, 120 - 2 * band, 90 - 2 * band);
  EXPECT_EQ(testing::MaxAbsDiff(a.image(inner), b.image(inner)), 0);
}

// The stratified trace of `win` through `e`, 8-bit, read with `reconstruction`
// (kLinear: the model the footprint gather approximates), each plane's run
// merged within `plane_merge_px` (empty: every plane on its own).
cv::Mat TraceWindow(PlaneStackTracer& tracer, const Eye& e, const cv::Rect& win, int spp,
                    Reconstruction reconstruction, std::vector<double> plane_merge_px = {}) {
  TraceSettings ts;
  ts.spp = spp;
  ts.window = win;
  ts.reconstruction = reconstruction;
  ts.plane_merge_px = std::move(plane_merge_px);
  return EncodeEightBit(tracer.Trace(e, ts));
}

TEST(FootprintRender, ConvergesToTheStratifiedTrace) {
  // Motorcycle at S = 6 D (blur up to 23 px) on a window across the
  // motorcycle's depth edges, against a 1024-spp stratified trace of the same
  // plane stack read with linear interpolation (the model the footprint
  // gather approximates): the footprint gather's PSNR is >= 40 dB and above
  // the paper's 317-ray tree's against the nearest-cell trace (its own model),
  // whose rays no longer share cells at this blur.
  const RgbdScene s = Motorcycle();
  const Eye e = Myope(6.0);
  const cv::Rect win(60, 250, 96, 64);
  PlaneStackTracer tracer(s, 14);
  const cv::Mat nearest = TraceWindow(tracer, e, win, 1024, Reconstruction::kNearest);
  const cv::Mat reference = TraceWindow(tracer, e, win, 1024, Reconstruction::kLinear);
  RenderSettings rs;
  rs.window = win;
  RenderSettings tree = TreeSettings();
  tree.window = win;
  const double fp = Compare(reference, EncodeEightBit(Render(s, e, rs).image)).psnr;
  const double tr = Compare(nearest, EncodeEightBit(Render(s, e, tree).image)).psnr;
  EXPECT_GE(fp, 40) << "tree " << tr;
  EXPECT_GT(fp, tr);
}

TEST(FootprintRender, PlaneGroupsRemoveTheLargeBlurEdgeError) {
  // Motorcycle at S = 24 D (blur up to 95 px; the 14 planes' parallax at the
  // pupil's rim is under 0.5 px) on a window across depth edges, against a
  // 256-spp linear trace of the plane stack without groups: the per-plane
  // rule (--plane-merge 0) charges each plane's nearer coverage to the whole
  // 12 px footprint (36 dB on the blur sweep's window at 100 px, 49 dB with
  // the default groups). Measured here: groups 46.1 dB, per plane 41.2 dB;
  // the trace with the groups' model (plane_merge_px from
  // PlaneMergeTolerances) 57.7 dB from the one without, at the 256-spp
  // traces' noise. Tolerances: groups >= 43 dB and >= 3 dB above the
  // per-plane rule; the two traces >= 52 dB apart (the groups approximate
  // the plane stack, not another scene).
  const RgbdScene s = Motorcycle();
  const Eye e = Myope(24.0);
  const cv::Rect win(60, 250, 64, 48);
  PlaneStackTracer tracer(s, 14);
  const cv::Mat reference = TraceWindow(tracer, e, win, 256, Reconstruction::kLinear);
  const std::vector<double> tolerances =
      PlaneMergeTolerances(FootprintRaysFor(e, tracer.planes(), s.focal_px, 0, kPlaneMergePx));
  ASSERT_EQ(tolerances.size(), 14u);
  const cv::Mat merged = TraceWindow(tracer, e, win, 256, Reconstruction::kLinear, tolerances);
  RenderSettings rs;
  rs.window = win;
  const double grouped = Compare(reference, EncodeEightBit(Render(s, e, rs).image)).psnr;
  rs.plane_merge_px = 0;
  const double per_plane = Compare(reference, EncodeEightBit(Render(s, e, rs).image)).psnr;
  EXPECT_GE(grouped, 43) << "per plane " << per_plane;
  EXPECT_GE(grouped, per_plane + 3);
  EXPECT_GE(Compare(reference, merged).psnr, 52);
}

TEST(LinearTrace, GridRaysOnAnInFocusPlaneAreTheImage) {
  // A linear-reconstruction trace of an eye in focus on a one-depth scene
  // reads every pixel at its centre: the image itself (1e-6).
  const RgbdScene s = NoiseScene(40, 30, 2.0, 300, 5);
  PlaneStackTracer tracer(s, 1);
  TraceSettings ts;
  ts.planes = 1;
  ts.spp = 16;
  ts.reconstruction = Reconstruction::kLinear;
  EXPECT_LT(testing::MaxAbsDiff(tracer.Trace(Myope(0.5), ts), s.color), 1e-6);
}

}  // namespace
}  // namespace lgtsim

namespace lgtsim {
namespace {

// A noise texture on three depths (0.5, 1 and 2 m in vertical bands), so the
// plane stack has occlusion edges and several planes.
RgbdScene BandedNoiseScene() {
  RgbdScene s = NoiseScene(150, 100, 1.0, 500, 11);
  s.depth_m(cv::Rect(0, 0, 50, 100)).setTo(0.5);
  s.depth_m(cv::Rect(100, 0, 50, 100)).setTo(2.0);
  return s;
}

TEST(Renderer, EqualsOneShotRenderBitForBitWhateverCameBefore) {
  // A persistent Renderer keeps its pyramid across eyes and grows it for a
  // larger blur; every image must still equal a fresh lgtsim::Render exactly
  // (tolerance 0: same terms, same texels, same order). S = 1.5 needs level 0
  // only, S = 14 pyramid levels up to 4, so the second render grows the
  // pyramid and the third runs a small blur on the grown one.
  const RgbdScene s = BandedNoiseScene();
  for (BorderRule border : {BorderRule::kClamp, BorderRule::kMirror}) {
    for (GatherModel model : {GatherModel::kFootprint, GatherModel::kTree}) {
      RenderSettings rs;
      rs.model = model;
      rs.border = border;
      Renderer renderer(s, rs);
      for (double S : {1.5, 14.0, 1.5, 6.0, 5.0, 9.0, 4.0}) {
        const RenderResult kept = renderer.Render(Myope(S));
        const RenderResult fresh = Render(s, Myope(S), rs);
        EXPECT_EQ(testing::MaxAbsDiff(kept.image, fresh.image), 0)
            << Name(model) << " border " << int(border) << " S " << S;
        EXPECT_EQ(kept.ray_count, fresh.ray_count);
        EXPECT_EQ(kept.border_band_px, fresh.border_band_px);
      }
      if (model == GatherModel::kFootprint) {
        EXPECT_EQ(renderer.pyramid_builds(), 2) << "built, then grown once";
      }
    }
  }
}

TEST(Renderer, SameEyeSkipsTheBuildAndSettingsRebuildOnlyWhatTheyChange) {
  const RgbdScene s = BandedNoiseScene();
  Renderer renderer(s);
  const Eye e = Myope(8.0);
  const RenderResult first = renderer.Render(e);
  EXPECT_GT(first.build_ms, 0);
  EXPECT_EQ(renderer.ray_builds(), 1);
  EXPECT_EQ(renderer.pyramid_builds(), 1);
  const RenderResult second = renderer.Render(e);
  EXPECT_EQ(second.build_ms, 0);  // nothing built: exactly zero, not a small time
  EXPECT_EQ(renderer.ray_builds(), 1);
  EXPECT_EQ(testing::MaxAbsDiff(first.image, second.image), 0);
  // A window needs nothing rebuilt, and is the window of the full image.
  RenderSettings windowed = renderer.settings();
  windowed.window = {10, 20, 60, 30};
  renderer.SetSettings(windowed);
  EXPECT_EQ(testing::MaxAbsDiff(renderer.Render(e).image, first.image(windowed.window)), 0);
  EXPECT_EQ(renderer.ray_builds(), 1);
  EXPECT_EQ(renderer.pyramid_builds(), 1);
  // Another eye rebuilds the rays, not the pyramid it fits in.
  renderer.Render(Myope(7.0));
  EXPECT_EQ(renderer.ray_builds(), 2);
  EXPECT_EQ(renderer.pyramid_builds(), 1);
  // A plane count change rebuilds the stack, the rays and the pyramid.
  RenderSettings fewer = windowed;
  fewer.planes = 5;
  renderer.SetSettings(fewer);
  EXPECT_EQ(renderer.stack().count(), 5);
  const RenderResult five = renderer.Render(Myope(7.0));
  EXPECT_EQ(renderer.ray_builds(), 3);
  EXPECT_EQ(renderer.pyramid_builds(), 2);
  EXPECT_EQ(testing::MaxAbsDiff(five.image, Render(s, Myope(7.0), fewer).image), 0);
  // A refused eye leaves the renderer usable.
  Eye bad = e;
  bad.pupil_mm = -1;
  EXPECT_THROW(renderer.Render(bad), Error);
  EXPECT_EQ(testing::MaxAbsDiff(renderer.Render(Myope(7.0)).image, five.image), 0);
}

TEST(PlaneStack, OneValueForTreeTracerAndFootprints) {
  // The tracer built on the renderer's stack reads the very same index map.
  const RgbdScene s = BandedNoiseScene();
  const Renderer renderer(s);
  const PlaneStackTracer tracer(s, renderer.stack());
  EXPECT_EQ(tracer.stack().index.data, renderer.stack().index.data);
  EXPECT_EQ(tracer.planes().all_diopters(), renderer.stack().planes.all_diopters());
  EXPECT_EQ(renderer.stack().count(), 14);
}

// The linear trace of `win` (float, linear light) of the footprint gather's
// model for lattice radius `lattice` (0: as Render chooses): its plane
// groups and, when `match_spread`, its level-0 spread match, as `trace
// --reconstruction linear --plane-merge 0.5 [--match-spread]` traces it.
cv::Mat TraceGatherModel(PlaneStackTracer& tracer, const RgbdScene& s, const Eye& e, const cv::Rect& win,
                         int spp, bool match_spread, int lattice = 0) {
  const FootprintRays rays = FootprintRaysFor(e, tracer.planes(), s.focal_px, lattice, kPlaneMergePx);
  TraceSettings ts;
  ts.spp = spp;
  ts.window = win;
  ts.reconstruction = Reconstruction::kLinear;
  ts.plane_merge_px = PlaneMergeTolerances(rays);
  if (match_spread) ts.crossing_scale = rays.crossing_scale;
  return tracer.Trace(e, ts);
}

double RmsDiff(const cv::Mat& a, const cv::Mat& b) {
  return cv::norm(a, b, cv::NORM_L2) / std::sqrt(double(a.total()) * a.channels());
}

TEST(FootprintRender, EqualsTheConvergedTraceOfItsOwnModel) {
  // The default render against the stratified linear trace of its own model
  // (plane groups and, with crossing_scale, the level-0 spread match), RMS
  // in linear light of a [0, 1] noise texture (std 0.29).
  // 1. One plane at 1 m, S = 3 D, f = 500 px: a 4 px blur, every plane at
  //    level 0. With lattice 16 the trace with the
  //    spread match converges to the render: RMS 1.8e-3, 4.6e-4, 1.3e-4 at
  //    256, 1024, 4096 spp (the stratified estimate's own error, 4x down per
  //    4x spp; the rim cells' staircase is below it); without it the trace
  //    stays 1.1e-2 away. Tolerances: with <= 3e-4 at 4096 spp (2x the
  //    measured noise), without >= 10x that. At the default lattice (n = 3
  //    here) the trace with the match converges to 1.8e-3 (1.9e-3 at 1024
  //    spp, 1.8e-3 at 4096: the rim cells' bounding boxes against the true
  //    disc, a lattice approximation both models share only in the limit),
  //    still 6x closer than without: with <= 2.5e-3, without >= 3x with.
  const RgbdScene plane = NoiseScene(64, 48, 1.0, 500, 11);
  PlaneStackTracer flat(plane, 14);
  const Eye e = Myope(3.0);
  const cv::Rect win(8, 8, 48, 32);
  for (int lattice : {16, 0}) {
    RenderSettings rs;
    rs.window = win;
    rs.lattice_radius = lattice;
    const cv::Mat render = Render(plane, e, rs).image;
    const double with = RmsDiff(TraceGatherModel(flat, plane, e, win, 4096, true, lattice), render);
    const double without = RmsDiff(TraceGatherModel(flat, plane, e, win, 4096, false, lattice), render);
    std::printf("lattice %d: RMS with the spread match %.3g, without %.3g\n", lattice, with, without);
    EXPECT_LE(with, lattice ? 3e-4 : 2.5e-3) << lattice;
    EXPECT_GE(without, lattice ? 10 * 3e-4 : 3 * with) << lattice;
  }
  // 2. Depth edges (three depths, 14 planes) at S = 2 D, everything the
  //    default (lattice 3, groups), 256 spp: 8-bit PSNR with the match 52.4
  //    dB (47.8 with the old fixed level-0 tolerance; the groups of the
  //    gather bound boxes by their edges, the trace's
  //    rays by their crossings, and the independence approximation at the
  //    edges, docs/model-choices.md), without 30.3 dB. Tolerances: with >= 44
  //    dB, and >= 10 dB above without.
  const RgbdScene banded = BandedNoiseScene();
  PlaneStackTracer tracer(banded, 14);
  const cv::Rect band_win(10, 10, 130, 80);
  RenderSettings rs;
  rs.window = band_win;
  const cv::Mat render = EncodeEightBit(Render(banded, Myope(2.0), rs).image);
  const double with =
      Compare(EncodeEightBit(TraceGatherModel(tracer, banded, Myope(2.0), band_win, 256, true)), render).psnr;
  const double without =
      Compare(EncodeEightBit(TraceGatherModel(tracer, banded, Myope(2.0), band_win, 256, false)), render)
          .psnr;
  std::printf("depth edges: PSNR with the spread match %.2f dB, without %.2f dB\n", with, without);
  EXPECT_GE(with, 44);
  EXPECT_GE(with, without + 10);
  // 3. On the box levels the match takes out what the samples' boxes and
  //    their interpolation add: at S = 20 D (36 px of blur, every plane on
  //    level 1 or above) the scales are 0.976 (measured: about 5 % of the
  //    variance). Bounds 0.95 to 0.995: the identity (no match, as the
  //    box levels had before they were not decimated) fails.
  const FootprintRays large =
      FootprintRaysFor(Myope(20.0), tracer.planes(), banded.focal_px, 0, kPlaneMergePx);
  ASSERT_EQ(large.crossing_scale.size(), 14u);
  for (int k = 0; k < 14; ++k) {
    EXPECT_GE(large.footprint[k].level, 1) << k;
    for (const double s : {large.crossing_scale[k].scale_x, large.crossing_scale[k].scale_y}) {
      EXPECT_GE(s, 0.95) << k;
      EXPECT_LE(s, 0.995) << k;
    }
  }
}

}  // namespace
TEST(FootprintRender, PlaneGroupsKeepAPlaneInFocusSharp) {
  // The plane groups' tolerance is a fraction of each plane's widest
  // footprint (merge_px 2^floor(log2 w), at least merge_px / 8), not a
  // fixed share of a pixel on level 0, which moved a plane in focus by up
  // to half of it. The default render against the linear trace of the model
  // without groups (its spread match only), 1024 spp, three depths of a
  // [0, 1] noise texture (the harshest texture: every pixel an edge).
  // Measured (8-bit PSNR): S = 2 D (the near band in focus) 40.8 dB; with
  // the fixed level-0 tolerances it replaced, 36.1 dB (0.125 px, the old
  // default) and 26.5 dB (0.5 px); with no floor 52.1 dB, at 3-5x the
  // gather's time at 1 px of blur. S = 5 D (2.5 to 4.5 D of defocus) 46.1
  // dB. Without groups 56.1 / 52.7 (the trace's noise and the lattice).
  // Tolerances: 38 and 43 dB, about 3 dB under the measurements (38 fails
  // the old default).
  const RgbdScene banded = BandedNoiseScene();
  PlaneStackTracer tracer(banded, 14);
  const cv::Rect win(10, 10, 130, 80);
  for (const auto& [S, floor_db] : {std::pair{2.0, 38.0}, std::pair{5.0, 43.0}}) {
    const Eye e = Myope(S);
    TraceSettings ts;
    ts.spp = 1024;
    ts.window = win;
    ts.reconstruction = Reconstruction::kLinear;
    ts.crossing_scale =
        FootprintRaysFor(e, tracer.planes(), banded.focal_px, 0, kPlaneMergePx).crossing_scale;
    RenderSettings rs;
    rs.window = win;
    const double psnr =
        Compare(EncodeEightBit(tracer.Trace(e, ts)), EncodeEightBit(Render(banded, e, rs).image)).psnr;
    std::printf("S = %.0f D: PSNR against the model without groups %.2f dB\n", S, psnr);
    EXPECT_GE(psnr, floor_db) << S;
  }
}

}  // namespace lgtsim
