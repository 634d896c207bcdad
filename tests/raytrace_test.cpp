// The Embree ray tracer over the plane stack (raytrace/plane_stack_tracer.h):
// with the tree's rays it is the tree's image at every pixel; with
// stratified rays it converges, and the tree is within SSIM 0.99 of its
// converged image; the output does not depend on the thread count; the
// `lgtsim trace` command writes images and refuses bad input.
#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <random>
#include <sstream>
#include <tuple>

#include "core/error.h"
#include "core/image.h"
#include "core/pupil.h"
#include "core/scene.h"
#include "lgt/render.h"
#include "raytrace/embree_scene.h"
#include "raytrace/plane_stack_tracer.h"
#include "test_util.h"
#include "validate/metrics.h"

namespace lgtsim {
namespace {

namespace fs = std::filesystem;

// The equivalence tolerance of issue 3: the tracer sums 1/NR per ray in
// double, the tree weight * colour per node in float; the same cells, so
// only float rounding of a few hundred terms in [0, 1] separates them
// (about 1e-6 in practice).
constexpr double kEquivalence = 1e-5;

RgbdScene Motorcycle(double depth_scale) {
  SceneOptions o;
  o.depth_scale = depth_scale;
  return LoadMiddlebury(testing::MotorcycleDir(), o);
}

Eye MakeEyeFor(double S, double C, double axis, double accommodation = 0, double pupil_mm = 4) {
  Eye e;
  e.refraction = {S, C, axis};
  e.accommodation_D = accommodation;
  e.pupil_mm = pupil_mm;
  return e;
}

// The eyes of the acceptance list: defocus, accommodation, astigmatism.
struct NamedEye {
  const char* name;
  Eye eye;
};
std::vector<NamedEye> AcceptanceEyes() {
  return {{"defocus S=3", MakeEyeFor(3, 0, 0)},
          // A 0.5 D hyperope (S = -0.5) accommodating 1.6 D to focus near the scene.
          {"accommodation S=-0.5 a=1.6", MakeEyeFor(-0.5, 0, 0, 1.6)},
          {"astigmatism S=1 C=3 axis 20", MakeEyeFor(1, 3, 20)}};
}

cv::Mat TraceGrid(PlaneStackTracer& tracer, const Eye& eye, int planes, cv::Rect window = {},
                  TraceMethod method = TraceMethod::kPacket16, TraceStats* stats = nullptr) {
  TraceSettings s;
  s.planes = planes;
  s.sampling = PupilSampling::kGrid;
  s.window = window;
  s.method = method;
  return tracer.Trace(eye, s, stats);
}

void ExpectGridEqualsRender(const RgbdScene& scene, const Eye& eye, int planes, const std::string& what) {
  RenderSettings rs = TreeSettings();
  rs.planes = planes;
  const cv::Mat tree = Render(scene, eye, rs).image;
  PlaneStackTracer tracer(scene, planes);
  TraceStats st;
  const cv::Mat traced = TraceGrid(tracer, eye, planes, {}, TraceMethod::kPacket16, &st);
  ASSERT_EQ(traced.size(), tree.size());
  const double err = testing::MaxAbsDiff(traced, tree);
  EXPECT_LT(err, kEquivalence) << what;
  std::printf(
      "[ equivalence ] %-40s max |trace - render| = %.3g over %dx%d px, %.1f Mrays/s, "
      "%lld guard checks, %lld corrections\n",
      what.c_str(), err, tree.cols, tree.rows, st.rays_per_s * 1e-6, static_cast<long long>(st.guard_checks),
      static_cast<long long>(st.corrections));
}

// ---- Equivalence with the tree ----------------------------------------------

// Motorcycle, full image, at depth scales 0.4 and 1, for each acceptance eye
// (one test each, a few seconds apiece).
class GridEqualsTreeOnMotorcycle : public ::testing::TestWithParam<std::tuple<double, int>> {};

TEST_P(GridEqualsTreeOnMotorcycle, AtEveryPixel) {
  const auto [depth_scale, eye_index] = GetParam();
  const NamedEye e = AcceptanceEyes()[eye_index];
  RgbdScene scene = Motorcycle(depth_scale);
  ExpectGridEqualsRender(scene, e.eye, 14,
                         std::string(e.name) + " x" + std::to_string(depth_scale).substr(0, 3));
  // The same depth with white-noise colours on a window across the bike's
  // edges: there one ray with another cell than the tree's moves its pixel by
  // about 0.3 / 317 = 1e-3, a hundred times the tolerance, so equal images
  // mean equal cell choices, even where the photograph is flat.
  cv::randu(scene.color, 0.0, 1.0);
  const cv::Rect crop(250, 150, 200, 150);
  RenderSettings rs = TreeSettings();
  rs.window = crop;
  PlaneStackTracer tracer(scene, 14);
  EXPECT_LT(testing::MaxAbsDiff(TraceGrid(tracer, e.eye, 14, crop), Render(scene, e.eye, rs).image),
            kEquivalence)
      << e.name << " noise colours";
}

INSTANTIATE_TEST_SUITE_P(PlaneStackTracer, GridEqualsTreeOnMotorcycle,
                         ::testing::Combine(::testing::Values(0.4, 1.0), ::testing::Values(0, 1, 2)));

// Synthetic scenes with occluders: a textured background, near squares
// and a slanted bar, planes at round diopters and f = 1000 px, so many grid
// rays cross planes exactly on cell edges (f r (D - S) i / n = 0.5 for
// S = 3, D = 0.5, i = 1): the ties the guard band must get right.
RgbdScene OccluderScene(int width, int height, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(0.f, 1.f);
  cv::Mat color(height, width, CV_32FC3), depth(height, width, CV_32FC1, cv::Scalar(2.0));  // 0.5 D
  for (int y = 0; y < height; ++y)
    for (int x = 0; x < width; ++x) color.at<cv::Vec3f>(y, x) = {u(rng), u(rng), u(rng)};
  depth(cv::Rect(width / 5, height / 4, width / 4, height / 3)).setTo(1.0 / 3.0);  // 3 D occluder
  depth(cv::Rect(width / 2, height / 2, width / 3, height / 3)).setTo(0.5);        // 2 D
  for (int y = 0; y < height; ++y)                                                 // a 1 D slanted bar
    for (int x = 0; x < width; ++x)
      if (std::abs(x - width / 3 - 0.4 * y) < 3) depth.at<float>(y, x) = 1.0f;
  depth(cv::Rect(width - 12, 0, 12, height)).setTo(1.0 / 3.0);  // occluder on the border
  return MakeScene(color, depth, 1000.0);
}

TEST(PlaneStackTracer, GridEqualsTreeOnSyntheticOccluders) {
  for (uint32_t seed : {1u, 2u}) {
    const RgbdScene scene = OccluderScene(160, 120, seed);
    for (const NamedEye& e : AcceptanceEyes())
      for (int planes : {6, 14}) {
        ExpectGridEqualsRender(scene, e.eye, planes,
                               std::string(e.name) + " synthetic, " + std::to_string(planes) + " planes");
        // A large pupil: long blur, rays leave the image (the border clamp).
        Eye wide = e.eye;
        wide.pupil_mm = 8;
        ExpectGridEqualsRender(scene, wide, planes, std::string(e.name) + " 8 mm pupil");
      }
  }
}

TEST(PlaneStackTracer, BlurBeyondTheBorderMarginRebuildsAndStillEqualsTree) {
  // A strong hyperope (S = -20 D) with an 8 mm pupil: rays reach about 90 px
  // past their pixel, beyond the default 64-px border margin, so the tracer
  // rebuilds its rectangles wider and the border clamp still holds.
  const RgbdScene scene = OccluderScene(160, 120, 4);
  const Eye eye = MakeEyeFor(-20, 0, 0, 0, 8);
  RenderSettings rs = TreeSettings();
  rs.planes = 6;
  const cv::Mat tree = Render(scene, eye, rs).image;
  PlaneStackTracer tracer(scene, 6);
  TraceStats st;
  const cv::Mat traced = TraceGrid(tracer, eye, 6, {}, TraceMethod::kPacket16, &st);
  EXPECT_GT(st.build_ms, 0.0);  // the rebuild happened
  EXPECT_LT(testing::MaxAbsDiff(traced, tree), kEquivalence);
  EXPECT_LT(
      testing::MaxAbsDiff(TraceGrid(tracer, eye, 6, cv::Rect(0, 0, 40, 30), TraceMethod::kFilterFunction),
                          tree(cv::Rect(0, 0, 40, 30))),
      kEquivalence);
}

TEST(PlaneStackTracer, EveryMethodAndCropEqualsTree) {
  // The single-ray and filter-function baselines, crops and encoded mixing
  // follow the same rule: all equal the tree (the filter decides with
  // CellAt directly, the others through the guard band).
  const RgbdScene scene = Motorcycle(0.4);
  const cv::Rect crop(300, 180, 90, 60);
  for (const NamedEye& e : AcceptanceEyes()) {
    RenderSettings rs = TreeSettings();
    rs.window = crop;
    const cv::Mat tree = Render(scene, e.eye, rs).image;
    PlaneStackTracer tracer(scene, 14);
    for (TraceMethod m : {TraceMethod::kPacket16, TraceMethod::kSingleRay, TraceMethod::kFilterFunction})
      EXPECT_LT(testing::MaxAbsDiff(TraceGrid(tracer, e.eye, 14, crop, m), tree), kEquivalence)
          << e.name << " " << Name(m);
    rs.mix_encoded = true;
    TraceSettings ts;
    ts.sampling = PupilSampling::kGrid;
    ts.window = crop;
    ts.mix_encoded = true;
    EXPECT_LT(testing::MaxAbsDiff(tracer.Trace(e.eye, ts), Render(scene, e.eye, rs).image), kEquivalence)
        << e.name << " encoded";
  }
}

TEST(PlaneStackTracer, EmbreeAgreesWithCellAtOutsideGuardBand) {
  // The design's precision claim, measured without the guard band: a
  // checkerboard of two planes (every cell edge is an occupancy edge) of
  // Motorcycle's size and focal length, random rays over the whole image
  // (borders included) with slopes up to 8 mrad (blur up to about 16 px);
  // wherever Embree's float plane differs from CellAt's double rule, the
  // crossing must lie within a small fraction of kGuardPx of a cell edge.
  const int W = 741, H = 500;
  const double f = 994.978;
  cv::Mat color(H, W, CV_32FC3, cv::Scalar(0.5, 0.5, 0.5)), depth(H, W, CV_32FC1);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) depth.at<float>(y, x) = (x + y) % 2 ? 2.0f : 0.5f;  // plane 1 : plane 0
  const RgbdScene scene = MakeScene(color, depth, f);
  PlaneStackTracer tracer(scene, 2);
  const cv::Mat& P = tracer.plane_index();
  const double D0 = tracer.planes().diopters(0);
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(-1, 1);
  std::uniform_int_distribution<int> px(0, W - 1), py(0, H - 1);
  int mismatches = 0;
  double worst = 0;  // distance to the nearest cell edge, px, over mismatches
  const int n = 400000;
  for (int i = 0; i < n; ++i) {
    PupilRay r{u(rng) * 2e-3, u(rng) * 2e-3, u(rng) * 8e-3, u(rng) * 8e-3};
    const int cx = px(rng), cy = py(rng);
    const CellOffset c = CellAt(r, D0, f);
    const int qx = std::clamp(cx + c.dx, 0, W - 1), qy = std::clamp(cy + c.dy, 0, H - 1);
    const int expected = P.at<uchar>(qy, qx) == 0 ? 0 : 1;
    if (tracer.EmbreeFirstPlane(r, cx, cy) != expected) {
      ++mismatches;
      const double ax = f * (r.px * D0 + r.sx), ay = -f * (r.py * D0 + r.sy);
      const double dx = std::abs(ax - std::floor(ax) - 0.5), dy = std::abs(ay - std::floor(ay) - 0.5);
      worst = std::max(worst, std::min(dx, dy));
    }
  }
  std::printf(
      "[ precision   ] %d of %d random rays disagree (Embree float vs CellAt), all within %.2g px of a "
      "cell edge; guard band %.3g px\n",
      mismatches, n, worst, PlaneStackTracer::kGuardPx);
  // A factor 4 of safety between Embree's measured float error and the band.
  EXPECT_LT(worst, PlaneStackTracer::kGuardPx / 4);
}

// ---- Convergence ------------------------------------------------------------

double Rmse(const cv::Mat& a, const cv::Mat& b) {
  const double n = cv::norm(a, b, cv::NORM_L2);
  return n / std::sqrt(double(a.total() * a.channels()));
}

cv::Mat TraceStratified(PlaneStackTracer& tracer, const Eye& eye, int spp, uint64_t seed, cv::Rect window) {
  TraceSettings s;
  s.sampling = PupilSampling::kStratified;
  s.spp = spp;
  s.seed = seed;
  s.window = window;
  return tracer.Trace(eye, s);
}

TEST(PlaneStackTracer, StratifiedErrorHalvesWhenSamplesQuadruple) {
  // Motorcycle, depth scale 0.4, S = 3 (blur discs of 4 to 10 px): on a crop
  // across the bike's edges, RMSE against a 4096-spp reference (another seed,
  // so its own error is independent) at 16, 64 and 256 spp. Monte Carlo
  // error falls as spp^-1/2 (ratio 2 per quadrupling); stratification can
  // only do better (up to spp^-3/4, ratio 2.8, for the discontinuous pupil
  // integrand here). The test asks for each ratio in [1.6, 3.5]: below 1.6 the
  // estimator is not converging as it should; above 3.5 it would be faster
  // than stratified sampling allows, i.e. the error is not really measured
  // (e.g. correlated with the reference). The reference's own error (about
  // 1/16 of the 16-spp error, added in quadrature) barely moves the ratios.
  const RgbdScene scene = Motorcycle(0.4);
  PlaneStackTracer tracer(scene, 14);
  const Eye eye = MakeEyeFor(3, 0, 0);
  const cv::Rect crop(330, 200, 64, 64);
  const cv::Mat reference = TraceStratified(tracer, eye, 4096, 1000, crop);
  std::vector<double> rmse;
  for (int spp : {16, 64, 256}) rmse.push_back(Rmse(TraceStratified(tracer, eye, spp, 7, crop), reference));
  std::printf(
      "[ convergence ] RMSE vs 4096 spp (linear): 16 spp %.5f, 64 spp %.5f, 256 spp %.5f; ratios %.2f %.2f\n",
      rmse[0], rmse[1], rmse[2], rmse[0] / rmse[1], rmse[1] / rmse[2]);
  for (int i = 0; i + 1 < 3; ++i) {
    EXPECT_GT(rmse[i] / rmse[i + 1], 1.6) << i;
    EXPECT_LT(rmse[i] / rmse[i + 1], 3.5) << i;
  }
  // The tree's 317 grid rays against the same reference: a deterministic
  // quadrature on par with a few hundred stratified samples.
  RenderSettings rs = TreeSettings();
  rs.window = crop;
  const double tree = Rmse(Render(scene, eye, rs).image, reference);
  std::printf("[ convergence ] tree (317 grid rays) RMSE vs 4096 spp: %.5f\n", tree);
  EXPECT_LT(tree, rmse[0]);
}

TEST(PlaneStackTracer, TreeWithinSsim099OfConvergedImage) {
  // Issue 3's acceptance: Motorcycle, depth scale 0.4, S = 3, the tree's image
  // within SSIM 0.99 of a 4096-spp stratified trace, on a 160 x 120 crop
  // over the front wheel and fork (SSIM as validate/metrics.h computes it,
  // on 8-bit sRGB as written to PNG, 5-px border left out).
  const RgbdScene scene = Motorcycle(0.4);
  const Eye eye = MakeEyeFor(3, 0, 0);
  const cv::Rect crop(60, 250, 160, 120);
  PlaneStackTracer tracer(scene, 14);
  const cv::Mat reference = TraceStratified(tracer, eye, 4096, 1, crop);
  RenderSettings rs = TreeSettings();
  rs.window = crop;
  const cv::Mat tree = Render(scene, eye, rs).image;
  const ImageComparison c = Compare(EncodeEightBit(reference), EncodeEightBit(tree));
  std::printf("[ ssim        ] tree vs 4096-spp trace on crop %d,%d,%d,%d: SSIM %.5f, PSNR %.2f dB\n", crop.x,
              crop.y, crop.width, crop.height, c.ssim, c.psnr);
  EXPECT_GT(c.ssim, 0.99);
}

// ---- Determinism ------------------------------------------------------------

TEST(PlaneStackTracer, SameSeedSameImageForOneAndTwoThreads) {
  const RgbdScene scene = Motorcycle(0.4);
  PlaneStackTracer tracer(scene, 14);
  const Eye eye = MakeEyeFor(1, 3, 20);
  const cv::Rect crop(200, 100, 120, 80);
  cv::Mat one, two, grid_one, grid_two;
  {
    tbb::global_control limit(tbb::global_control::max_allowed_parallelism, 1);
    one = TraceStratified(tracer, eye, 64, 42, crop);
    grid_one = TraceGrid(tracer, eye, 14, crop);
  }
  {
    tbb::global_control limit(tbb::global_control::max_allowed_parallelism, 2);
    two = TraceStratified(tracer, eye, 64, 42, crop);
    grid_two = TraceGrid(tracer, eye, 14, crop);
  }
  EXPECT_EQ(testing::MaxAbsDiff(one, two), 0.0);
  EXPECT_EQ(testing::MaxAbsDiff(grid_one, grid_two), 0.0);
  // Another seed gives another image (the seed is used) ...
  EXPECT_GT(testing::MaxAbsDiff(one, TraceStratified(tracer, eye, 64, 43, crop)), 0.0);
  // ... and a crop is the window of the full image (pixel index of the full image).
  const cv::Mat wider = TraceStratified(tracer, eye, 64, 42, cv::Rect(180, 90, 160, 100));
  EXPECT_EQ(testing::MaxAbsDiff(wider(cv::Rect(20, 10, 120, 80)), one), 0.0);
}

TEST(PlaneStackTracer, RefusesBadSettings) {
  const RgbdScene scene = OccluderScene(40, 30, 3);
  PlaneStackTracer tracer(scene, 6);
  TraceSettings s;
  s.planes = 6;
  s.spp = 0;
  EXPECT_THROW(tracer.Trace(MakeEyeFor(3, 0, 0), s), Error);
  s.spp = 4;
  s.planes = 5;
  EXPECT_THROW(tracer.Trace(MakeEyeFor(3, 0, 0), s), Error);
  s.planes = 6;
  s.window = cv::Rect(30, 20, 20, 20);
  EXPECT_THROW(tracer.Trace(MakeEyeFor(3, 0, 0), s), Error);
  s.window = {};
  EXPECT_THROW(tracer.Trace(MakeEyeFor(3, 0, 0, 0, -1), s), Error);
  EXPECT_THROW(PlaneStackTracer(scene, 0), Error);
  // The footprint gather's crossing scales: one per plane, 0 to 1, and only
  // for the linear reconstruction.
  s.crossing_scale.assign(6, CrossingScale{});
  EXPECT_THROW(tracer.Trace(MakeEyeFor(3, 0, 0), s), Error);  // nearest
  s.reconstruction = Reconstruction::kLinear;
  EXPECT_NO_THROW(tracer.Trace(MakeEyeFor(3, 0, 0), s));
  s.crossing_scale[2].scale_y = 1.5;
  EXPECT_THROW(tracer.Trace(MakeEyeFor(3, 0, 0), s), Error);
  s.crossing_scale.assign(5, CrossingScale{});
  EXPECT_THROW(tracer.Trace(MakeEyeFor(3, 0, 0), s), Error);
}

TEST(EmbreeScene, EmbreeErrorsBecomeLgtsimErrors) {
  // Embree's error callback is routed to lgtsim::Error: a geometry ID used
  // twice is Embree's "invalid argument", reported with Embree's message.
  const EmbreeDevice device;
  EmbreeScene scene(device, RTC_SCENE_FLAG_NONE, RTC_BUILD_QUALITY_MEDIUM);
  EmbreeGeometry quad(device, RTC_GEOMETRY_TYPE_QUAD);
  auto* v = static_cast<float*>(quad.NewBuffer(RTC_BUFFER_TYPE_VERTEX, RTC_FORMAT_FLOAT3, 12, 4));
  auto* q = static_cast<unsigned*>(quad.NewBuffer(RTC_BUFFER_TYPE_INDEX, RTC_FORMAT_UINT4, 16, 1));
  const float corners[12] = {0, 0, 1, 1, 0, 1, 1, 1, 1, 0, 1, 1};
  std::copy(corners, corners + 12, v);
  for (unsigned i = 0; i < 4; ++i) q[i] = i;
  quad.Commit();
  scene.Attach(quad, 3);
  try {
    scene.Attach(quad, 3);
    FAIL() << "attaching twice under one ID should throw";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("Embree"), std::string::npos) << e.what();
  }
}

// ---- lgtsim trace -----------------------------------------------------------

class TraceCli : public ::testing::Test {
 protected:
  fs::path dir = testing::TempDir("trace");
  std::string scene = "--scene " + testing::MotorcycleDir() + " --depth-scale 0.4";
  void ExpectRefused(const std::string& args, const std::string& needle, const fs::path& out) {
    testing::ExpectRefused(args, needle, {out}, dir / "log.txt");
  }
};

TEST_F(TraceCli, WritesPngAndExrAndReportsRaysPerSecond) {
  const fs::path png = dir / "strat.png", exr = dir / "grid.exr", log = dir / "run.txt";
  ASSERT_EQ(testing::RunLgtsim(
                "trace " + scene + " --sphere 3 --spp 4 --seed 5 --crop 100,100,80,60 -o " + png.string(),
                log.string()),
            0)
      << testing::ReadText(log);
  EXPECT_EQ(ReadColor(png.string()).size(), cv::Size(80, 60));
  EXPECT_NE(testing::ReadText(log).find("Mrays/s"), std::string::npos) << testing::ReadText(log);
  ASSERT_EQ(testing::RunLgtsim("trace " + scene +
                                   " --rx \"-0.50 -1.00 x 20\" --focus 0.9 --sampling grid "
                                   "--crop 300,200,64,48 --stats --threads 1 -o " +
                                   exr.string(),
                               log.string()),
            0)
      << testing::ReadText(log);
  EXPECT_NE(testing::ReadText(log).find("rays_per_s"), std::string::npos) << testing::ReadText(log);
  // The EXR holds linear floats: equal to render's window to the equivalence tolerance.
  const fs::path tree = dir / "tree.exr";
  ASSERT_EQ(
      testing::RunLgtsim("render " + scene +
                         " --gather tree --rx \"-0.50 -1.00 x 20\" --focus 0.9 --crop 300,200,64,48 -o " +
                         tree.string()),
      0);
  EXPECT_LT(testing::MaxAbsDiff(ReadRaw(exr.string()), ReadRaw(tree.string())), kEquivalence);
}

TEST_F(TraceCli, RefusesBadInputWithoutPartialOutput) {
  const fs::path out = dir / "bad.png";
  ExpectRefused("trace " + scene + " --sphere 3 --spp 0 -o " + out.string(), "--spp", out);
  ExpectRefused("trace " + scene + " --sphere 3 --spp -3 -o " + out.string(), "--spp", out);
  ExpectRefused("trace " + scene + " --sampling grid --spp 16 -o " + out.string(), "--spp applies to", out);
  ExpectRefused("trace " + scene + " --sampling random -o " + out.string(), "--sampling", out);
  ExpectRefused("trace " + scene + " --crop 700,400,100,200 -o " + out.string(), "lies outside", out);
  ExpectRefused("trace " + scene + " --pupil 0 -o " + out.string(), "pupil", out);
  ExpectRefused("trace " + scene + " --planes 0 -o " + out.string(), "--planes", out);
  ExpectRefused("trace --scene " + (dir / "missing").string() + " -o " + out.string(), "missing", out);
  ExpectRefused("trace " + scene + " -o " + (dir / "bad.xyz").string(), "xyz", dir / "bad.xyz");
}

}  // namespace
}  // namespace lgtsim
