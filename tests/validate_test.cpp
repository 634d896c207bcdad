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
#include "core/pupil.h"
#include "core/image.h"
#include "test_util.h"
#include "lgt/point_spread.h"
#include "validate/capture.h"
#include "validate/chart.h"
#include "validate/metrics.h"
#include "validate/wave_psf.h"
#include "validate/report_io.h"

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
  if (!p) { rc = -1; return out; }
  char buf[4096];
  size_t n;
  while ((n = std::fread(buf, 1, sizeof buf, p)) > 0) out.append(buf, n);
  const int status = ::pclose(p);
  rc = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return out;
}

// scikit-image's figures for two PNG files (tests/skimage_metrics.py). Fails
// the test, never skips, when Python or scikit-image is missing.
nlohmann::json SkimageMetrics(const fs::path& a, const fs::path& b, const std::string& roi = "") {
  int rc = 0;
  const std::string cmd = Python() + " " + LGTSIM_TESTS_DIR + "/skimage_metrics.py " + a.string() + " " +
                          b.string() + (roi.empty() ? "" : " " + roi) + " 2>&1";
  const std::string out = Capture(cmd, rc);
  EXPECT_EQ(rc, 0) << "scikit-image reference failed (run scripts/install-deps.sh):\n" << out;
  if (rc != 0) return {};
  return nlohmann::json::parse(out);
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

void ExpectAgreesWithSkimage(const cv::Mat& a, const cv::Mat& b, const std::string& name, cv::Rect roi = {}) {
  const fs::path dir = testing::TempDir("metrics");
  const fs::path pa = dir / (name + "_a.png"), pb = dir / (name + "_b.png");
  WritePng(pa, a);
  WritePng(pb, b);
  const std::string roi_text = roi.empty() ? "" : std::to_string(roi.x) + "," + std::to_string(roi.y) + "," +
                                                      std::to_string(roi.width) + "," + std::to_string(roi.height);
  const nlohmann::json ref = SkimageMetrics(pa, pb, roi_text);
  ASSERT_FALSE(ref.is_null()) << name;
  CompareOptions o;
  o.roi = roi;
  const ImageComparison r = Compare(ReadEightBit(pa.string()), ReadEightBit(pb.string()), o);
  EXPECT_NEAR(r.ssim, ref["ssim"].get<double>(), kSsimAgreement) << name;
  for (int c = 0; c < 3; ++c)
    EXPECT_NEAR(r.ssim_per_channel[c], ref["ssim_per_channel"][c].get<double>(), kSsimAgreement) << name << " " << c;
  const double ref_psnr = JsonToDouble(ref["psnr"]);
  if (std::isinf(ref_psnr))
    EXPECT_TRUE(std::isinf(r.psnr)) << name;
  else
    EXPECT_NEAR(r.psnr, ref_psnr, kPsnrAgreement) << name;
  for (int c = 0; c < 3; ++c) {
    const double rc = JsonToDouble(ref["psnr_per_channel"][c]);
    if (std::isinf(rc)) EXPECT_TRUE(std::isinf(r.psnr_per_channel[c]));
    else EXPECT_NEAR(r.psnr_per_channel[c], rc, kPsnrAgreement) << name << " " << c;
  }
  std::printf("%-10s ssim %.6f (skimage %.6f)  psnr %s dB (skimage %s)\n", name.c_str(), r.ssim,
              ref["ssim"].get<double>(), FormatDecibels(r.psnr, 4).c_str(), FormatDecibels(ref_psnr, 4).c_str());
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
  ExpectAgreesWithSkimage(a, blurred, "blurred");
  ExpectAgreesWithSkimage(a, noisy, "noisy");
  ExpectAgreesWithSkimage(a, jpeg, "jpeg");
  ExpectAgreesWithSkimage(noisy, mixed, "dimmed");
  ExpectAgreesWithSkimage(a, noisy, "roi", cv::Rect(13, 17, 200, 101));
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
  ExpectAgreesWithSkimage(a, a, "identical");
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
  for (const auto& [delta_axis, delta_across, axis] : {std::tuple{3.0, 1.5, 30.0}, std::tuple{-2.5, -2.5, 0.0},
                                                         std::tuple{0.4, 2.6, 118.0}}) {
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
    std::printf("delta %.2f/%.2f D axis %.0f: tree xx %.2f yy %.2f xy %.2f | wave xx %.2f yy %.2f xy %.2f px^2\n",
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
  const double v_per_px = std::numbers::pi * spec.pupil_mm * 1e-3 / (spec.wavelength_nm * 1e-9) / spec.focal_px;
  cv::Mat airy(psf.size(), CV_64F);
  for (int r = 0; r < psf.rows; ++r)
    for (int x = 0; x < psf.cols; ++x) {
      const double v = v_per_px * std::hypot(x - c, r - c);
      airy.at<double>(r, x) = v < 1e-12 ? 1.0 : std::pow(2 * std::cyl_bessel_j(1.0, v) / v, 2);
    }
  airy /= cv::sum(airy)[0];
  double peak;
  cv::minMaxLoc(airy, nullptr, &peak);
  EXPECT_LT(cv::norm(psf, airy, cv::NORM_INF) / peak, 0.01);
  // First minimum along the row through the centre, refined by a parabola.
  const double expected = 1.22 * spec.wavelength_nm * 1e-9 / (spec.pupil_mm * 1e-3) * spec.focal_px;
  int best = c + 1;
  for (int x = c + 1; x < c + static_cast<int>(1.5 * expected); ++x)
    if (psf.at<double>(c, x) < psf.at<double>(c, best)) best = x;
  const double y0 = psf.at<double>(c, best - 1), y1 = psf.at<double>(c, best), y2 = psf.at<double>(c, best + 1);
  const double zero = best - c + 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2);
  std::printf("Airy first zero: %.3f px (1.22 lambda/A = %.3f px)\n", zero, expected);
  EXPECT_NEAR(zero / expected, 1.0, 0.01);
}

}  // namespace
}  // namespace lgtsim
