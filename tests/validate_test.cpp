// Tests of validate/: the metrics against scikit-image, the eye chart and its
// layout, the wave-optics capture model against the tree's geometric PSF and
// the Airy pattern, Table 2, and the commands' refusals of bad input.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <numbers>
#include <sstream>
#include <tuple>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/error.h"
#include "core/eye.h"
#include "core/image.h"
#include "core/pupil.h"
#include "core/text_io.h"
#include "experiments/table2.h"
#include "lgt/point_spread.h"
#include "test_util.h"
#include "validate/capture.h"
#include "validate/chart.h"
#include "validate/metrics.h"
#include "validate/wave_psf.h"

namespace lgtsim {
namespace {

namespace fs = std::filesystem;

// The interpreter that has scikit-image: $LGTSIM_PYTHON, else python3 on PATH
// (the one scripts/install-deps.sh installs scikit-image into).
std::string Python() {
  const char* env = std::getenv("LGTSIM_PYTHON");
  return env && *env ? env : "python3";
}

// Runs a shell command and returns its stdout; `rc` gets the exit status.
std::string Capture(const std::string& cmd, int& rc) {
  std::string out;
  FILE* p = ::popen(cmd.c_str(), "r");
  if (!p) {
    rc = -1;
    return out;
  }
  char buf[4096];
  size_t n;
  while ((n = std::fread(buf, 1, sizeof buf, p)) > 0) out.append(buf, n);
  const int status = ::pclose(p);
  rc = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return out;
}

// scikit-image's figures for pairs of PNG files (tests/skimage_metrics.py, one
// process for all). Fails the test, never skips, when Python or scikit-image
// is missing.
struct SkimagePair {
  fs::path a, b;
  std::string roi;
};
std::vector<nlohmann::json> SkimageMetrics(const std::vector<SkimagePair>& pairs) {
  std::string cmd = Python() + " " + LGTSIM_TESTS_DIR + "/skimage_metrics.py";
  for (size_t i = 0; i < pairs.size(); ++i)
    cmd += (i ? " -- " : " ") + pairs[i].a.string() + " " + pairs[i].b.string() +
           (pairs[i].roi.empty() ? "" : " " + pairs[i].roi);
  int rc = 0;
  const std::string out = Capture(cmd + " 2>&1", rc);
  EXPECT_EQ(rc, 0) << "scikit-image reference failed (run scripts/install-deps.sh):\n" << out;
  std::vector<nlohmann::json> results;
  if (rc != 0) return results;
  std::istringstream lines(out);
  for (std::string line; std::getline(lines, line);)
    if (!line.empty() && line[0] == '{') results.push_back(nlohmann::json::parse(line));
  EXPECT_EQ(results.size(), pairs.size()) << out;
  return results;
}
nlohmann::json SkimageMetrics(const fs::path& a, const fs::path& b, const std::string& roi = "") {
  const auto r = SkimageMetrics({{a, b, roi}});
  return r.empty() ? nlohmann::json() : r[0];
}

void WritePng(const fs::path& p, const cv::Mat& rgb8) {
  cv::Mat bgr;
  cv::cvtColor(rgb8, bgr, cv::COLOR_RGB2BGR);
  ASSERT_TRUE(cv::imwrite(p.string(), bgr));
}

cv::Mat Motorcycle() { return ReadEightBit(testing::MotorcycleDir() + "/im0.png"); }

// Agreement asked of the metrics by issue 5: SSIM to 1e-4, PSNR to 1e-3 dB. Both
// implementations do the same double-precision arithmetic, so they meet it by
// orders of magnitude; the bounds are the acceptance's, not loosened.
constexpr double kSsimAgreement = 1e-4, kPsnrAgreement = 1e-3;

struct MetricsCase {
  std::string name;
  cv::Mat a, b;
  cv::Rect roi;
};

// Every case against scikit-image, in one Python process.
void ExpectAgreeWithSkimage(const std::vector<MetricsCase>& cases) {
  const fs::path dir = testing::TempDir("metrics");
  std::vector<SkimagePair> pairs;
  for (const MetricsCase& c : cases) {
    const fs::path pa = dir / (c.name + "_a.png"), pb = dir / (c.name + "_b.png");
    WritePng(pa, c.a);
    WritePng(pb, c.b);
    const cv::Rect& r = c.roi;
    pairs.push_back({pa, pb,
                     r.empty() ? ""
                               : std::to_string(r.x) + "," + std::to_string(r.y) + "," +
                                     std::to_string(r.width) + "," + std::to_string(r.height)});
  }
  const std::vector<nlohmann::json> refs = SkimageMetrics(pairs);
  ASSERT_EQ(refs.size(), cases.size());
  for (size_t i = 0; i < cases.size(); ++i) {
    const std::string& name = cases[i].name;
    const nlohmann::json& ref = refs[i];
    CompareOptions o;
    o.roi = cases[i].roi;
    const ImageComparison r =
        Compare(ReadEightBit(pairs[i].a.string()), ReadEightBit(pairs[i].b.string()), o);
    EXPECT_NEAR(r.ssim, ref["ssim"].get<double>(), kSsimAgreement) << name;
    for (int c = 0; c < 3; ++c)
      EXPECT_NEAR(r.ssim_per_channel[c], ref["ssim_per_channel"][c].get<double>(), kSsimAgreement)
          << name << " " << c;
    const double ref_psnr = JsonToDouble(ref["psnr"]);
    if (std::isinf(ref_psnr))
      EXPECT_TRUE(std::isinf(r.psnr)) << name;
    else
      EXPECT_NEAR(r.psnr, ref_psnr, kPsnrAgreement) << name;
    for (int c = 0; c < 3; ++c) {
      const double rc = JsonToDouble(ref["psnr_per_channel"][c]);
      if (std::isinf(rc))
        EXPECT_TRUE(std::isinf(r.psnr_per_channel[c]));
      else
        EXPECT_NEAR(r.psnr_per_channel[c], rc, kPsnrAgreement) << name << " " << c;
    }
    std::printf("%-10s ssim %.6f (skimage %.6f, diff %.1e)  psnr %s dB (skimage %s)\n", name.c_str(), r.ssim,
                ref["ssim"].get<double>(), std::abs(r.ssim - ref["ssim"].get<double>()),
                FormatDecibels(r.psnr, 6).c_str(), FormatDecibels(ref_psnr, 6).c_str());
  }
}

TEST(Metrics, AgreeWithScikitImageOnBlurredNoisyAndJpegVariants) {
  const cv::Mat a = Motorcycle();
  cv::Mat blurred, noisy, jpeg, mixed;
  cv::GaussianBlur(a, blurred, cv::Size(0, 0), 2.0);
  cv::Mat noise(a.size(), CV_32FC3);
  cv::RNG rng(5);
  rng.fill(noise, cv::RNG::NORMAL, 0, 6);
  cv::Mat af;
  a.convertTo(af, CV_32F);
  cv::Mat(af + noise).convertTo(noisy, CV_8U);
  std::vector<uchar> bytes;
  cv::imencode(".jpg", a, bytes, {cv::IMWRITE_JPEG_QUALITY, 60});
  jpeg = cv::imdecode(bytes, cv::IMREAD_UNCHANGED);
  blurred.convertTo(mixed, CV_8U, 0.9, 10);  // dimmed and lifted: the luminance term at work
  ExpectAgreeWithSkimage({{"blurred", a, blurred, {}},
                          {"noisy", a, noisy, {}},
                          {"jpeg", a, jpeg, {}},
                          {"dimmed", noisy, mixed, {}},
                          {"roi", a, noisy, cv::Rect(13, 17, 200, 101)},
                          {"identical", a, a, {}}});
}

TEST(Metrics, IdenticalImagesGiveOneAndInfinity) {
  const cv::Mat a = Motorcycle();
  const ImageComparison r = Compare(a, a, {.roi = {}, .want_map = true});
  // 1 up to double rounding in the filter sums (scikit-image's own result differs from 1 likewise).
  EXPECT_NEAR(r.ssim, 1.0, 1e-12);
  EXPECT_TRUE(std::isinf(r.psnr) && r.psnr > 0);
  EXPECT_EQ(r.ssim_map.size(), a.size());
  EXPECT_EQ(FormatDecibels(r.psnr), "inf");
  EXPECT_EQ(JsonNumber(r.psnr), "inf");
}

TEST(Metrics, RefuseMismatchedSizesAndRoisOutside) {
  const cv::Mat a = Motorcycle();
  EXPECT_THROW(Compare(a, a(cv::Rect(0, 0, 100, 100)).clone()), Error);
  EXPECT_THROW(Compare(a, a, {.roi = cv::Rect(700, 0, 100, 100), .want_map = false}), Error);
  EXPECT_THROW(Compare(a(cv::Rect(0, 0, 10, 10)), a(cv::Rect(0, 0, 10, 10))), Error);
}

TEST(Metrics, EncodeEightBitMatchesWrittenPng) {
  cv::Mat linear(37, 53, CV_32FC3);
  cv::RNG rng(3);
  rng.fill(linear, cv::RNG::UNIFORM, -0.1, 1.1);
  const fs::path p = testing::TempDir("encode") / "e.png";
  WriteImage(p.string(), linear);
  EXPECT_EQ(cv::norm(EncodeEightBit(linear), ReadEightBit(p.string()), cv::NORM_INF), 0);
}

// `lgtsim compare` prints the same figures as scikit-image, as JSON.
TEST(CompareCommand, JsonAgreesWithScikitImage) {
  const fs::path dir = testing::TempDir("compare_cmd");
  const cv::Mat a = Motorcycle();
  cv::Mat b;
  cv::GaussianBlur(a, b, cv::Size(0, 0), 1.2);
  WritePng(dir / "a.png", a);
  WritePng(dir / "b.png", b);
  const fs::path json = dir / "c.json";
  ASSERT_EQ(testing::RunLgtsim("compare " + (dir / "a.png").string() + " " + (dir / "b.png").string() +
                               " --json " + json.string() + " --ssim-map " + (dir / "map.exr").string()),
            0);
  const nlohmann::json got = ReadJsonFile(json.string()), ref = SkimageMetrics(dir / "a.png", dir / "b.png");
  ASSERT_FALSE(ref.is_null());
  EXPECT_NEAR(got["ssim"].get<double>(), ref["ssim"].get<double>(), kSsimAgreement);
  EXPECT_NEAR(JsonToDouble(got["psnr"]), JsonToDouble(ref["psnr"]), kPsnrAgreement);
  ASSERT_EQ(got["ssim_per_channel"].size(), 3u);
  EXPECT_TRUE(fs::exists(dir / "map.exr"));
  // Identical files: PSNR "inf" in the JSON.
  ASSERT_EQ(testing::RunLgtsim("compare " + (dir / "a.png").string() + " " + (dir / "a.png").string() +
                               " --json " + json.string()),
            0);
  EXPECT_EQ(ReadJsonFile(json.string())["psnr"], "inf");
}

// --- The wave-optics PSF against the tree and against Airy ---------------------

// At large defocus the wave PSF tends to geometric optics, whose rays are the
// tree's (eqs. 1-3): a 3 D / 1.5 D astigmatic blur at 4 mm over the paper's
// camera pixel (56 x 28 px) must have the tree's second moments, along both
// meridians and crossed (orientation), within 5 % (issue 5). Measured: the
// tree is ~2 % above a continuous disc (its 317-point lattice includes the
// boundary), the wave PSF ~1 % below (its window cuts the diffraction tail),
// so 3 % apart at most; cell rounding and pixel integration add ~1/12 px^2.
TEST(WavePsf, SecondMomentsMatchTheTreeAtLargeDefocus) {
  const double D = 1 / 7.0, f_px = kPaperCameraFocalPx;
  for (const auto& [delta_axis, delta_across, axis] :
       {std::tuple{3.0, 1.5, 30.0}, std::tuple{-2.5, -2.5, 0.0}, std::tuple{0.4, 2.6, 118.0}}) {
    Eye eye;
    eye.pupil_mm = 4;
    eye.refraction = {D + delta_axis, delta_across - delta_axis, axis};
    const cv::Mat tree = RenderPointSpread(eye, MakePupilGrid(314), D, f_px);
    WavePsfSpec spec;
    spec.pupil_mm = 4;
    spec.wavelength_nm = 510;
    spec.defocus_axis_D = delta_axis;
    spec.defocus_across_D = delta_across;
    spec.axis_deg = axis;
    spec.focal_px = f_px;
    const cv::Mat wave = WavePointSpread(spec);
    const SpreadMoments t = MeasureMoments(tree), w = MeasureMoments(wave);
    const double scale = std::sqrt(t.xx * t.yy);
    std::printf(
        "delta %.2f/%.2f D axis %.0f: tree xx %.2f yy %.2f xy %.2f | wave xx %.2f yy %.2f xy %.2f px^2\n",
        delta_axis, delta_across, axis, t.xx, t.yy, t.xy, w.xx, w.yy, w.xy);
    EXPECT_NEAR(w.xx / t.xx, 1.0, 0.05);
    EXPECT_NEAR(w.yy / t.yy, 1.0, 0.05);
    EXPECT_NEAR((w.xy - t.xy) / scale, 0.0, 0.05);  // crossed moment, relative to the blur's size
    EXPECT_NEAR(w.mean_x, wave.cols / 2, 1e-6);     // centred: even aberrations
    EXPECT_NEAR(w.mean_y, wave.rows / 2, 1e-6);
  }
}

// In focus, the wave PSF is the Airy pattern (2 J1(v) / v)^2, v = pi A theta / lambda,
// first zero at 1.22 lambda / A. Sampled at pixel centres over 1e5 px focal
// length (first zero at 15.6 px), it must match the analytic pattern to 1 % of
// the peak everywhere (the pupil spans >= 128 samples with an anti-aliased edge:
// its diameter is right to ~0.1 %, the pattern to a few 1e-3 of the peak), and
// its first minimum along x must lie at 1.22 lambda / A within 1 %.
TEST(WavePsf, InFocusIsTheAiryPattern) {
  WavePsfSpec spec;
  spec.pupil_mm = 4;
  spec.wavelength_nm = 510;
  spec.focal_px = 1e5;
  spec.integrate_pixel = false;
  const cv::Mat psf = WavePointSpread(spec);
  const int c = psf.cols / 2;
  const double v_per_px =
      std::numbers::pi * spec.pupil_mm * 1e-3 / (spec.wavelength_nm * 1e-9) / spec.focal_px;
  cv::Mat airy(psf.size(), CV_64F);
  for (int r = 0; r < psf.rows; ++r)
    for (int x = 0; x < psf.cols; ++x) {
      const double v = v_per_px * std::hypot(x - c, r - c);
      airy.at<double>(r, x) = v < 1e-12 ? 1.0 : std::pow(2 * std::cyl_bessel_j(1.0, v) / v, 2);
    }
  airy /= cv::sum(airy)[0];
  double peak;
  cv::minMaxLoc(airy, nullptr, &peak);
  const double deviation = cv::norm(psf, airy, cv::NORM_INF) / peak;
  std::printf("largest deviation from (2 J1(v)/v)^2: %.2e of the peak\n", deviation);
  EXPECT_LT(deviation, 0.01);
  // First minimum along the row through the centre, refined by a parabola.
  const double expected = 1.22 * spec.wavelength_nm * 1e-9 / (spec.pupil_mm * 1e-3) * spec.focal_px;
  int best = c + 1;
  for (int x = c + 1; x < c + static_cast<int>(1.5 * expected); ++x)
    if (psf.at<double>(c, x) < psf.at<double>(c, best)) best = x;
  const double y0 = psf.at<double>(c, best - 1), y1 = psf.at<double>(c, best),
               y2 = psf.at<double>(c, best + 1);
  const double zero = best - c + 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2);
  std::printf("Airy first zero: %.3f px (1.22 lambda/A = %.3f px)\n", zero, expected);
  EXPECT_NEAR(zero / expected, 1.0, 0.01);
}

// --- The eye chart ------------------------------------------------------------

TEST(Chart, OptotypesAreSizedInLogMarForTheCamera) {
  // logMAR 0: 5 arcmin; at the paper's camera (4649 px) that is 6.76 px.
  EXPECT_NEAR(OptotypeSizePx(0.0, kPaperCameraFocalPx), kPaperCameraFocalPx * 5 * std::numbers::pi / 10800,
              1e-12);
  EXPECT_NEAR(OptotypeSizePx(1.0, 1000) / OptotypeSizePx(0.0, 1000), 10.0, 1e-12);
  const Chart chart = DrawChart({});
  const ChartLayout& L = chart.layout;
  EXPECT_EQ(chart.image.size(), cv::Size(1000, 700));
  ASSERT_FALSE(L.optotypes.empty());
  EXPECT_NEAR(L.optotypes.back().logmar, 0.0, 1e-9);  // the smallest row is always drawn
  for (const Optotype& e : L.optotypes) {
    EXPECT_NEAR(e.size_px, OptotypeSizePx(e.logmar, L.focal_px), 1e-9);
    // Every E's centre lies on its middle arm: ink (area-weighted edges aside).
    EXPECT_LT(
        chart.image.at<cv::Vec3f>(static_cast<int>(std::lround(e.y)), static_cast<int>(std::lround(e.x)))[0],
        0.5);
  }
  EXPECT_GE(L.fiducials.size(), 8u);
  for (const Fiducial& f : L.fiducials)
    EXPECT_LT(
        chart.image.at<cv::Vec3f>(static_cast<int>(std::lround(f.y)), static_cast<int>(std::floor(f.x)))[0],
        0.05);
  // White patches: no ink within the margin around them.
  ASSERT_FALSE(L.white_patches.empty());
  for (const WhitePatch& p : L.white_patches) {
    const cv::Rect grown =
        cv::Rect(p.x - L.margin_px, p.y - L.margin_px, p.w + 2 * L.margin_px, p.h + 2 * L.margin_px) &
        cv::Rect(0, 0, L.width, L.height);
    double lo;
    cv::minMaxLoc(chart.image(grown).reshape(1), &lo);
    EXPECT_EQ(lo, 1.0);
  }
}

// The fiducial ring: 9 along the top and the bottom and 5 on each side by
// default (28), radius 2.3 % of the short side, none within 4 radii of
// another, all in view at the 14 % magnification of Table 2's +2.25 D lens
// (dot and its ~42 px blur inside the frame); a radius that would crowd them
// is refused.
TEST(Chart, FiducialRingKeepsDotsApartAndInViewOfTheLenses) {
  const Chart chart = DrawChart({});
  const ChartLayout& L = chart.layout;
  ASSERT_EQ(L.fiducials.size(), 28u);
  const double cx = (L.width - 1) / 2.0, cy = (L.height - 1) / 2.0;
  for (size_t i = 0; i < L.fiducials.size(); ++i) {
    const Fiducial& f = L.fiducials[i];
    EXPECT_EQ(f.radius_px, 16.0);
    for (size_t j = 0; j < i; ++j)
      EXPECT_GT(std::hypot(f.x - L.fiducials[j].x, f.y - L.fiducials[j].y), 4 * f.radius_px) << i << " " << j;
    const double reach = 1.138 * f.radius_px + 21;  // magnified dot plus the blur's radius at 2.25 D
    const double mx = cx + 1.138 * (f.x - cx), my = cy + 1.138 * (f.y - cy);
    EXPECT_TRUE(mx - reach > 0 && my - reach > 0 && mx + reach < L.width - 1 && my + reach < L.height - 1)
        << i;
  }
  ChartOptions o;
  o.fiducials_per_row = 5, o.fiducials_per_side = 1, o.fiducial_radius_px = 8;
  const Chart small = DrawChart(o);
  EXPECT_EQ(small.layout.fiducials.size(), 12u);
  EXPECT_EQ(small.layout.fiducials[0].radius_px, 8.0);
  o.fiducials_per_row = 9, o.fiducial_radius_px = 30;  // 100 px apart along the rows
  EXPECT_THROW(DrawChart(o), Error);
  o.fiducial_radius_px = 16, o.fiducials_per_row = 1;
  EXPECT_THROW(DrawChart(o), Error);
}

TEST(Chart, LayoutJsonRoundTripsWithTheAgreedKeys) {
  const Chart chart = DrawChart({});
  const fs::path p = testing::TempDir("chart") / "chart.json";
  WriteChartLayout(p.string(), chart.layout);
  const nlohmann::json j = ReadJsonFile(p.string());
  for (const char* key :
       {"width", "height", "distance_m", "focal_px", "fiducials", "white_patches", "optotypes"})
    EXPECT_TRUE(j.contains(key)) << key;
  EXPECT_TRUE(j["fiducials"][0].contains("radius_px"));
  EXPECT_TRUE(j["white_patches"][0].contains("w"));
  EXPECT_TRUE(j["optotypes"][0].contains("size_px"));
  const ChartLayout back = ReadChartLayout(p.string());
  EXPECT_EQ(back.fiducials.size(), chart.layout.fiducials.size());
  EXPECT_EQ(back.optotypes.size(), chart.layout.optotypes.size());
  EXPECT_EQ(back.white_patches[2].x, chart.layout.white_patches[2].x);
  EXPECT_EQ(back.optotypes[7].orientation_deg, chart.layout.optotypes[7].orientation_deg);
  EXPECT_THROW(ChartLayoutFromJson(nlohmann::json{{"width", 3}}), Error);
}

TEST(Chart, StepWedgeIsGreyAtItsReflectancesAndClearOfTheInk) {
  ChartOptions o;
  o.step_wedge = true;
  const Chart chart = DrawChart(o);
  ASSERT_EQ(chart.layout.grey_steps.size(), std::size(kStepWedgeReflectance));
  const cv::Rect frame(0, 0, chart.image.cols, chart.image.rows);
  for (const GreyStep& g : chart.layout.grey_steps) {
    const cv::Rect r(g.x, g.y, g.w, g.h);
    ASSERT_EQ(r & frame, r);
    // Whole pixels at the step's reflectance (float: 1e-6).
    double lo, hi;
    cv::minMaxLoc(chart.image(r).reshape(1), &lo, &hi);
    EXPECT_NEAR(lo, g.reflectance, 1e-6);
    EXPECT_NEAR(hi, g.reflectance, 1e-6);
    // No letter or dot reaches into the step or the paper bands the
    // calibration reads a quarter step above and below it.
    const cv::Rect bands(g.x, g.y - g.h / 2, g.w, 2 * g.h);
    for (const Optotype& e : chart.layout.optotypes)
      EXPECT_TRUE((bands & cv::Rect(int(e.x - e.size_px), int(e.y - e.size_px), int(2 * e.size_px),
                                    int(2 * e.size_px)))
                      .empty());
    for (const Fiducial& f : chart.layout.fiducials)
      EXPECT_TRUE((bands & cv::Rect(int(f.x - f.radius_px), int(f.y - f.radius_px), int(2 * f.radius_px) + 1,
                                    int(2 * f.radius_px) + 1))
                      .empty());
  }
  const ChartLayout back = ChartLayoutFromJson(ChartLayoutToJson(chart.layout));
  ASSERT_EQ(back.grey_steps.size(), chart.layout.grey_steps.size());
  EXPECT_EQ(back.grey_steps[3].x, chart.layout.grey_steps[3].x);
  EXPECT_EQ(back.grey_steps[3].reflectance, chart.layout.grey_steps[3].reflectance);
  EXPECT_TRUE(
      DrawChart({}).layout.grey_steps.empty());  // off by default: the charts in use stay as they were
}

// --- The modelled capture ---------------------------------------------------------

CameraModel PaperCamera() {
  CameraModel c;
  c.focal_px = kPaperCameraFocalPx;
  return c;
}

TEST(Capture, IsReproducibleFromItsSeed) {
  ChartOptions co;
  co.width = 320;
  co.height = 240;
  co.focal_px = 1500;
  const Chart chart = DrawChart(co);
  CameraModel cam = PaperCamera();
  cam.focal_px = 1500;
  const TrialLens lens{1, -0.5, 30};
  const CaptureResult a = CaptureChart(chart.image, 7, lens, cam, 9),
                      b = CaptureChart(chart.image, 7, lens, cam, 9),
                      c = CaptureChart(chart.image, 7, lens, cam, 10);
  EXPECT_EQ(a.jpeg, b.jpeg);
  EXPECT_NE(a.jpeg, c.jpeg);
  // Eq. 5 for a chart at 7 m: M = 1 / (1 - v F (1 - v / d)) (core/spectacle_lens.h).
  const double near = 1 - 0.054 / 7;
  EXPECT_NEAR(a.truth["magnification_axis"].get<double>(), 1 / (1 - 0.054 * near), 1e-12);
  EXPECT_NEAR(a.truth["magnification_across"].get<double>(), 1 / (1 - 0.054 * 0.5 * near), 1e-12);
  // Chromatic power: S_c = S M (mu_c - 1) / (mu_y - 1).
  EXPECT_NEAR(a.truth["effective_power_axis_D"][0].get<double>(), 1 / (1 - 0.054) * 0.4998 / 0.5085, 1e-12);
  EXPECT_NEAR(a.truth["effective_power_axis_D"][2].get<double>(), 1 / (1 - 0.054) * 0.5152 / 0.5085, 1e-12);
  EXPECT_NEAR(a.truth["gain"].get<double>(), 0.92, 1e-12);
  // Lateral colour: M_c = 1 / (1 - v P_c (1 - v / d)), P_c = P (mu_c - 1) / (mu_y - 1); green is the nominal
  // M.
  for (int c = 0; c < 3; ++c) {
    const double k = (kLensIndex[c] - 1) / (kLensIndexYellow - 1);
    EXPECT_NEAR(a.truth["magnification_axis_per_channel"][c].get<double>(), 1 / (1 - 0.054 * k * near), 1e-12)
        << c;
    EXPECT_NEAR(a.truth["magnification_across_per_channel"][c].get<double>(),
                1 / (1 - 0.054 * 0.5 * k * near), 1e-12)
        << c;
  }
  EXPECT_EQ(a.truth["magnification_axis_per_channel"][1].get<double>(),
            a.truth["magnification_axis"].get<double>());
}

// Flat white through the sensor model at JPEG quality 100: the noise must be
// the shot and read noise of the electrons the white fills, scaled by the
// sRGB slope. Measured in luma Y = .299 R + .587 G + .114 B, which JPEG at 100
// keeps (its chroma is subsampled and rounded, which adds a B-channel error of
// 1.772^2 / 12 DN^2): sigma_Y^2 = .447 (sigma^2 + 1/12) + 2/12 (8-bit RGB,
// then the rounding of Y and of its DCT coefficients). 10 %: 25,600 samples
// give the standard deviation to ~0.5 %, and the rounding terms are modelled
// as uniform and independent, which they are only roughly.
TEST(Capture, NoiseIsTheSensorsShotAndReadNoise) {
  const cv::Mat white(200, 200, CV_32FC3, cv::Scalar::all(1.0));
  CameraModel cam = PaperCamera();
  cam.jpeg_quality = 100;
  const CaptureResult r = CaptureChart(white, 7, std::nullopt, cam, 3);
  cv::Mat f;
  r.image(cv::Rect(20, 20, 160, 160)).convertTo(f, CV_64F);
  cv::Mat y;
  cv::transform(f, y, cv::Matx13d(0.299, 0.587, 0.114));
  cv::Scalar mean, sd;
  cv::meanStdDev(y, mean, sd);
  const double e = cam.white_level * cam.full_well_e, v = cam.white_level;
  const double slope = 1.055 / 2.4 * std::pow(v, 1 / 2.4 - 1) * 255;  // d(sRGB)/d(linear), DN
  const double sensor = std::sqrt(e + cam.read_noise_e * cam.read_noise_e) / cam.full_well_e * slope;
  const double expected = std::sqrt(0.447 * (sensor * sensor + 1.0 / 12) + 2.0 / 12);
  std::printf("white %.2f DN, sensor noise %.3f DN per channel, luma noise %.3f DN (model %.3f)\n", mean[0],
              sensor, sd[0], expected);
  EXPECT_NEAR(mean[0], LinearToSrgb(static_cast<float>(v)) * 255, 0.5);
  EXPECT_NEAR(sd[0] / expected, 1.0, 0.10);
}

// The lens magnifies about the image centre as eq. 5 says, each channel by its
// own M_c = 1 / (1 - v P_c) (lateral colour): a fiducial's centroid in a
// noise-free capture sits, in every channel, where MagnificationMap(M_c)
// sends it. Before the JPEG step it does so to 0.05 px (measured: the PSF is
// centro-symmetric, so blur does not move a centroid; what is left is the
// bilinear resampling and 8-bit rounding). JPEG's 4:2:0 chroma coding (even at
// quality 100) then moves the centroids of channels that are misregistered
// against each other by up to 0.37 px (measured on these two lenses, green
// included), hence 0.4 px. The lateral colour itself, red and blue against
// green, reaches 0.84 / 1.29 px at these dots, more than twice that: a
// capture without it fails the red/blue checks.
TEST(Capture, FiducialsMoveAsEquationFive) {
  constexpr double kTolPx = 0.4;
  const Chart chart = DrawChart({});
  CameraModel cam = PaperCamera();
  cam.noise = false;
  cam.jpeg_quality = 100;
  for (const TrialLens& lens : {TrialLens{2.25, 0, 0}, TrialLens{-0.25, -2.25, 69}}) {
    const CaptureResult r = CaptureChart(chart.image, 7, lens, cam, 1);
    const LensOptics o = LensOpticsFor(lens, true, 7);  // the chart at 7 m, as captured
    const cv::Mat lin = DecodeEightBit(r.image);
    double max_lateral = 0;  // largest red/blue displacement from green's place
    for (int c = 0; c < 3; ++c) {
      const cv::Matx23d g =
          MagnificationMap(o.mag_axis_c[c], o.mag_across_c[c], lens.axis_deg, chart.image.size());
      const cv::Matx23d green = MagnificationMap(o.mag_axis, o.mag_across, lens.axis_deg, chart.image.size());
      int checked = 0;
      for (const Fiducial& f : chart.layout.fiducials) {
        const double px = g(0, 0) * f.x + g(0, 1) * f.y + g(0, 2),
                     py = g(1, 0) * f.x + g(1, 1) * f.y + g(1, 2);
        const int reach = 45;
        if (px < reach || py < reach || px > lin.cols - reach - 1 || py > lin.rows - reach - 1) continue;
        max_lateral =
            std::max(max_lateral, std::hypot(px - (green(0, 0) * f.x + green(0, 1) * f.y + green(0, 2)),
                                             py - (green(1, 0) * f.x + green(1, 1) * f.y + green(1, 2))));
        double sw = 0, sx = 0, sy = 0;
        for (int y = static_cast<int>(py) - reach; y <= static_cast<int>(py) + reach; ++y)
          for (int x = static_cast<int>(px) - reach; x <= static_cast<int>(px) + reach; ++x) {
            const double w = std::max(0.0, 0.736 - lin.at<cv::Vec3f>(y, x)[c]);  // ink below the lit white
            sw += w;
            sx += w * x;
            sy += w * y;
          }
        EXPECT_NEAR(sx / sw, px, kTolPx) << "channel " << c << " at " << f.x << "," << f.y;
        EXPECT_NEAR(sy / sw, py, kTolPx) << "channel " << c << " at " << f.x << "," << f.y;
        ++checked;
      }
      EXPECT_GE(checked, 6);
    }
    std::printf("lens %+.2f %+.2f x %g: red/blue fiducials up to %.2f px from green's place\n", lens.sphere_D,
                lens.cylinder_D, lens.axis_deg, max_lateral);
    EXPECT_GT(max_lateral, 2 * kTolPx);  // the checks tell a capture with lateral colour from one without
  }
}

// --- Table 2 ---------------------------------------------------------------------------

// Issue 5's acceptance, at the default settings (the paper's camera: ISO 100
// APS-C noise, JPEG 90, white at 80 % of full scale): every row at least the
// paper's SSIM and PSNR, with and without chromatic aberration, and CA at
// least NCA. CA against NCA in SSIM is compared to 1e-4: the differences are
// a few 1e-5 either way, below the three decimals the paper prints (its CA and
// NCA SSIMs are equal in three rows); in PSNR CA must win outright.
TEST(Table2, EveryRowMeetsThePaperAtDefaultSettings) {
  const std::vector<Table2Row> rows = RunTable2({});
  ASSERT_EQ(rows.size(), 5u);
  for (const Table2Row& r : rows) {
    std::printf("row %d: CA %.5f %.3f dB (paper %.3f %.3f)  NCA %.5f %.3f dB (paper %.3f %.3f)  rays %d\n",
                r.paper.row, r.ca.ssim, r.ca.psnr, r.paper.ssim_ca, r.paper.psnr_ca, r.nca.ssim, r.nca.psnr,
                r.paper.ssim_nca, r.paper.psnr_nca, r.simulation.rays);
    EXPECT_EQ(r.source, "model");
    EXPECT_GE(r.ca.ssim, r.paper.ssim_ca) << r.paper.row;
    EXPECT_GE(r.ca.psnr, r.paper.psnr_ca) << r.paper.row;
    EXPECT_GE(r.nca.ssim, r.paper.ssim_nca) << r.paper.row;
    EXPECT_GE(r.nca.psnr, r.paper.psnr_nca) << r.paper.row;
    EXPECT_GE(r.ca.psnr, r.nca.psnr) << r.paper.row;
    EXPECT_GE(r.ca.ssim, r.nca.ssim - 1e-4) << r.paper.row;
    // The brightness ratio of the white patches recovers the lens's transmission
    // to 0.5 % (JPEG and noise over 4 patches of 900 px).
    for (double g : r.corrections.gain) EXPECT_NEAR(g, 0.92, 0.005) << r.paper.row;
  }
  const std::string csv = Table2Csv(rows);
  // The required columns first; the nominal-correction figures and the fitted values follow.
  EXPECT_EQ(csv.substr(0, csv.find('\n')).substr(0, 47), "row,S,C,axis,ssim_ca,psnr_ca,ssim_nca,psnr_nca,");
  for (const Table2Row& r : rows) {  // no calibration, no files: the nominal corrections, reported as such
    EXPECT_EQ(r.corrections_kind, "nominal");
    EXPECT_FALSE(r.fit.has_value());
    EXPECT_EQ(r.ca_nominal.psnr, r.ca.psnr);
  }
  EXPECT_NE(Table2Markdown(rows, {}).find("not photographed"), std::string::npos);
}

// The same pipeline on photographs: the modelled row 4 written as files and
// read back as the user's photographs gives the modelled row's figures.
TEST(Table2, PhotographsTakeTheCapturesPlace) {
  Table2Options o;
  o.rows = {4};
  const std::vector<Table2Row> modelled = RunTable2(o);
  const fs::path dir = testing::TempDir("photos");
  auto write = [](const fs::path& p, const std::vector<uchar>& b) {
    std::ofstream(p, std::ios::binary).write(reinterpret_cast<const char*>(b.data()), b.size());
  };
  write(dir / "ref.jpg", modelled[0].reference_jpeg);
  write(dir / "cap.jpg", modelled[0].capture_jpeg);
  o.photos[4] = {(dir / "ref.jpg").string(), (dir / "cap.jpg").string()};
  o.photo_layout = DrawChart(o.chart).layout;
  const std::vector<Table2Row> photos = RunTable2(o);
  ASSERT_EQ(photos.size(), 1u);
  EXPECT_EQ(photos[0].source, "photographs");
  EXPECT_DOUBLE_EQ(photos[0].ca.ssim, modelled[0].ca.ssim);
  EXPECT_DOUBLE_EQ(photos[0].nca.psnr, modelled[0].nca.psnr);
  // A capture of another size is refused before any work.
  cv::Mat small = modelled[0].capture(cv::Rect(0, 0, 500, 350)).clone();
  WritePng(dir / "small.png", small);
  o.photos[4].capture = (dir / "small.png").string();
  EXPECT_THROW(RunTable2(o), Error);
}

// The sweeps' claim: agreement breaks when the compensation is wrong. On row 2
// (C -0.5 x 82, the cheapest), a 20 degree axis error or ignoring the vertex
// distance (v = 0: no magnification, M across = 0.974 misregisters the
// chart's edge by ~13 px) must cost more than 3 dB: the noise and JPEG floor
// varies by ~0.1 dB between seeds, so 3 dB is a change the model causes.
TEST(Table2, AgreementBreaksWithAWrongAxisOrVertexDistance) {
  Table2Options o;
  o.rows = {2};
  const double good = RunTable2(o)[0].nca.psnr;
  Table2Options axis = o;
  axis.axis_error_deg = 20;
  Table2Options vertex = o;
  vertex.assumed_vertex_m = 0;
  const double bad_axis = RunTable2(axis)[0].nca.psnr, bad_vertex = RunTable2(vertex)[0].nca.psnr;
  std::printf("row 2 NCA PSNR: %.2f dB, axis +20: %.2f dB, v = 0: %.2f dB\n", good, bad_axis, bad_vertex);
  EXPECT_LT(bad_axis, good - 3);
  EXPECT_LT(bad_vertex, good - 3);
}

TEST(Table2, CorrectionsRoundTripThroughJson) {
  Corrections c;
  c.source = "fit";
  c.geometry = cv::Matx23d(1.01, 0.002, -3, 0.001, 0.98, 4);
  c.gain = {0.91, 0.92, 0.93};
  c.axis_deg = 69;
  c.power_axis_D = {-0.2, -0.25, -0.26};
  c.power_across_D = {-2.4, -2.5, -2.55};
  c.nominal_axis_D = -0.25;
  c.nominal_across_D = -2.5;
  const Corrections back = CorrectionsFromJson(nlohmann::json::parse(CorrectionsToJson(c).dump()));
  EXPECT_EQ(back.source, "fit");
  EXPECT_EQ(back.geometry, c.geometry);
  EXPECT_EQ(back.gain, c.gain);
  EXPECT_EQ(back.power_across_D, c.power_across_D);
  // Without per-channel maps every channel takes the green geometry.
  EXPECT_FALSE(back.lateral_colour);
  EXPECT_EQ(back.channel_geometry[0], c.geometry);
  EXPECT_EQ(back.channel_geometry[2], c.geometry);
  c.lateral_colour = true;
  c.channel_geometry = {cv::Matx23d(1.009, 0.002, -2.9, 0.001, 0.979, 4), c.geometry,
                        cv::Matx23d(1.011, 0.002, -3.1, 0.001, 0.981, 4)};
  const Corrections lateral = CorrectionsFromJson(nlohmann::json::parse(CorrectionsToJson(c).dump()));
  EXPECT_TRUE(lateral.lateral_colour);
  for (int ch = 0; ch < 3; ++ch) EXPECT_EQ(lateral.channel_geometry[ch], c.channel_geometry[ch]) << ch;
  nlohmann::json two = CorrectionsToJson(c);
  two["channel_geometry"].erase(2);
  EXPECT_THROW(CorrectionsFromJson(two), Error);
  // lgtsim calibrate writes them under "corrections".
  EXPECT_EQ(CorrectionsFromJson(nlohmann::json{{"corrections", CorrectionsToJson(c)}}).gain, c.gain);
  EXPECT_THROW(CorrectionsFromJson(nlohmann::json{{"gain", {1, 1, 1}}}), Error);
}

// --- The commands refuse bad input: a message, a non-zero exit, no output ------------------

class ValidateCli : public ::testing::Test {
 protected:
  fs::path dir = testing::TempDir("validate_cli");
  void ExpectRefused(const std::string& args, const std::string& needle,
                     const std::vector<fs::path>& outputs) {
    const fs::path log = dir / "log.txt";
    EXPECT_NE(testing::RunLgtsim(args, log.string()), 0) << args;
    const std::string msg = ReadTextFile(log.string());
    EXPECT_NE(msg.find(needle), std::string::npos) << "message was: " << msg;
    for (const fs::path& p : outputs) EXPECT_FALSE(fs::exists(p)) << p;
  }
};

TEST_F(ValidateCli, RefusesMismatchedUnreadableAndOutOfRangeInput) {
  const cv::Mat a = Motorcycle();
  WritePng(dir / "a.png", a);
  WritePng(dir / "half.png", a(cv::Rect(0, 0, 300, 200)).clone());
  std::ofstream(dir / "junk.png") << "not an image";
  const fs::path json = dir / "out.json", map = dir / "map.png";
  ExpectRefused("compare " + (dir / "a.png").string() + " " + (dir / "half.png").string() + " --json " +
                    json.string() + " --ssim-map " + map.string(),
                "differ in size", {json, map});
  ExpectRefused(
      "compare " + (dir / "a.png").string() + " " + (dir / "junk.png").string() + " --json " + json.string(),
      "cannot read", {json});
  ExpectRefused("compare " + (dir / "a.png").string() + " " + (dir / "missing.png").string(), "no such file",
                {});
  ExpectRefused("compare " + (dir / "a.png").string() + " " + (dir / "a.png").string() +
                    " --roi 700,0,100,100 --json " + json.string(),
                "outside", {json});
  // capture: an axis outside 0..180.
  ASSERT_EQ(
      testing::RunLgtsim("chart --width 300 --height 220 --focal-px 1500 -o " + (dir / "chart.png").string()),
      0);
  ASSERT_TRUE(fs::exists(dir / "chart.json"));
  const fs::path cap = dir / "cap.jpg";
  ExpectRefused(
      "capture --chart " + (dir / "chart.png").string() + " --cylinder -1 --axis 200 -o " + cap.string(),
      "0..180", {cap, dir / "cap_reference.jpg", dir / "cap_truth.json"});
  ExpectRefused("capture --chart " + (dir / "junk.png").string() + " --focal-px 1000 -o " + cap.string(),
                "cannot read", {cap, dir / "cap_reference.jpg", dir / "cap_truth.json"});
  ASSERT_EQ(testing::RunLgtsim("capture --chart " + (dir / "chart.png").string() + " --sphere 1 -o " +
                               cap.string()),
            0);
  EXPECT_TRUE(fs::exists(dir / "cap_reference.jpg") && fs::exists(dir / "cap_truth.json"));
  // table2 with photographs of different sizes, and an unreadable one: no output folder appears.
  const fs::path photos = dir / "photos", out = dir / "t2";
  fs::create_directories(photos / "row4");
  fs::copy_file(dir / "cap_reference.jpg", photos / "row4" / "reference.jpg");
  WritePng(photos / "row4" / "capture.png", a(cv::Rect(0, 0, 310, 220)).clone());  // the reference is 300x220
  fs::copy_file(dir / "chart.json", photos / "layout.json");
  ExpectRefused("table2 --out " + out.string() + " --row 4 --photos " + photos.string(), "but reference",
                {out});
  fs::remove(photos / "row4" / "capture.png");
  fs::copy_file(dir / "junk.png", photos / "row4" / "capture.png");
  ExpectRefused("table2 --out " + out.string() + " --row 4 --photos " + photos.string(), "cannot read",
                {out});
  ExpectRefused("chart -o " + (dir / "other.bmp").string(), "extension",
                {dir / "other.bmp", dir / "other.json"});
}

}  // namespace
}  // namespace lgtsim
