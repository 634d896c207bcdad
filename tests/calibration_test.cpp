// Lens calibration (calibration/): recovery of a known trial lens from
// modelled captures, robustness, refusals, and the `lgtsim calibrate` command.
//
// The captures here are made by a small generator of this test's own (the
// library does not contain it): an eye chart of dot fiducials (radius 9 px
// on a jittered 100 px grid, 150 dots), letter-like "E" optotypes and blank
// white cells, 1600 x 1100 px; the capture moves and turns the chart, then
// the lens magnifies each channel about the image centre by
// M = 1 / (1 - v P (mu_c - 1) / (mu_y - 1)) along phi and phi + 90, blurs it
// by the geometric defocus pillbox of the effective power (camera pupil 4 mm,
// f = 1400 px: a 20 mm lens across a 1600 px APS-C frame), multiplies by the
// lens' transmission per channel, and records it like the default
// camera: white at 80 % of full scale, shot noise from a 20,000 e- full well,
// 3 e- read noise, 8-bit sRGB, JPEG quality 90. The reference is the same
// chart without lens through the same camera.
#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <numbers>
#include <sstream>

#include "calibration/jpeg_colour.h"
#include "calibration/lens_calibration.h"
#include "core/error.h"
#include "core/image.h"
#include "core/text_io.h"
#include "experiments/table2.h"
#include "test_util.h"
#include "validate/capture.h"
#include "validate/chart.h"

namespace lgtsim {
namespace {

namespace fs = std::filesystem;
using calibration::CalibrateCapture;
using calibration::CalibrationOptions;
using calibration::LensCalibration;

constexpr double kDeg = std::numbers::pi / 180.0;

// ---- The test's chart and capture generator ------------------------------------------

struct Chart {
  cv::Mat reflectance;  // CV_32FC1: paper 1, ink 0.04
  nlohmann::json layout;
};

Chart DrawChart(uint64_t seed, bool with_dots = true, cv::Size size = {1600, 1100}) {
  constexpr int kShift = 4, kSub = 1 << kShift;  // cv drawing at 1/16 px
  constexpr int kSpacing = 100, kRadius = 9;
  constexpr double kJitter = 10;
  cv::Mat img(size, CV_8UC1, cv::Scalar(255));
  const cv::Scalar ink(10);  // reflectance 0.04 (stored linearly, not sRGB)
  cv::RNG rng(seed);
  nlohmann::json layout = {
      {"width", size.width}, {"height", size.height}, {"distance_m", 7.0}, {"focal_px", 1400.0}};
  layout["fiducials"] = nlohmann::json::array();
  layout["white_patches"] = nlohmann::json::array();
  layout["optotypes"] = nlohmann::json::array();
  for (int y = kSpacing; y <= size.height - kSpacing; y += kSpacing)
    for (int x = kSpacing; x <= size.width - kSpacing; x += kSpacing) {
      const double fx = x + rng.uniform(-kJitter, kJitter), fy = y + rng.uniform(-kJitter, kJitter);
      if (with_dots) {
        cv::circle(img, cv::Point(cvRound(fx * kSub), cvRound(fy * kSub)), kRadius * kSub, ink, cv::FILLED,
                   cv::LINE_AA, kShift);
        layout["fiducials"].push_back({{"x", std::round(fx * kSub) / kSub},
                                       {"y", std::round(fy * kSub) / kSub},
                                       {"radius_px", kRadius}});
      }
    }
  // Cells between the dots: an "E" optotype (30 px, strokes 6 px) in some, blank
  // white patches in others; both stay > 35 px from any dot centre.
  int cell = 0;
  for (int y = kSpacing + kSpacing / 2; y < size.height - kSpacing; y += kSpacing)
    for (int x = kSpacing + kSpacing / 2; x < size.width - kSpacing; x += kSpacing, ++cell) {
      if (cell % 3 == 2) {
        layout["white_patches"].push_back({{"x", x - 20}, {"y", y - 20}, {"w", 40}, {"h", 40}});
        continue;
      }
      const int turn = rng.uniform(0, 4);
      cv::Mat e(30, 30, CV_8UC1, cv::Scalar(255));
      e(cv::Rect(0, 0, 6, 30)).setTo(ink);
      for (int k = 0; k < 3; ++k) e(cv::Rect(0, 12 * k, 30, 6)).setTo(ink);
      for (int k = 0; k < turn; ++k) cv::rotate(e, e, cv::ROTATE_90_CLOCKWISE);
      e.copyTo(img(cv::Rect(x - 15, y - 15, 30, 30)));
      layout["optotypes"].push_back(  // the agreed keys: centre, letter height, logMAR at focal_px 1400
          {{"logmar", std::log10(30.0 / (1400.0 * 5 * M_PI / 10800))}, {"x", x}, {"y", y}, {"size_px", 30}});
    }
  cv::Mat f;
  img.convertTo(f, CV_32F, 1.0 / 255);
  return {f, layout};
}

struct CaptureSpec {
  TrialLens lens;
  double vertex_m = 0.054;                                      // Table 2's setup
  double distance_m = std::numeric_limits<double>::infinity();  // the chart's, in M (spectacle_lens.h)
  std::array<double, 3> gain = {0.925, 0.918, 0.905};           // lens transmission per channel
  std::array<double, 3> mu = kLensIndex;                        // the paper's indices
  cv::Point2d shift{0, 0};                                      // chart moved between the photos, px
  double rotation_deg = 0;                                      // and turned
  double chart_scale = 1;                                       // < 1: the chart fills part of the frame
  cv::Point2d chart_offset{0, 0};                               // its top-left corner in the frame
  int jpeg_quality = 90;                                        // 0: no JPEG
  uint64_t seed = 7;
};

struct Modelled {
  cv::Mat reference, capture;
};

// Elliptical pillbox with diameters (d_axis, d_perp) px, axis phi (display convention).
cv::Mat DefocusKernel(double d_axis, double d_perp, double axis_rad) {
  const double a = std::max(0.35, d_axis / 2), b = std::max(0.35, d_perp / 2);
  const int half = static_cast<int>(std::ceil(std::max(a, b))) + 1;
  cv::Mat k(2 * half + 1, 2 * half + 1, CV_32F, cv::Scalar(0));
  const double ux = std::cos(axis_rad), uy = -std::sin(axis_rad);
  constexpr int kS = 8;  // sub-samples per pixel side
  for (int y = -half; y <= half; ++y)
    for (int x = -half; x <= half; ++x) {
      int in = 0;
      for (int sy = 0; sy < kS; ++sy)
        for (int sx = 0; sx < kS; ++sx) {
          const double dx = x + (sx + 0.5) / kS - 0.5, dy = y + (sy + 0.5) / kS - 0.5;
          const double along = dx * ux + dy * uy, across = -dx * uy + dy * ux;
          in += (along * along) / (a * a) + (across * across) / (b * b) <= 1;
        }
      k.at<float>(y + half, x + half) = static_cast<float>(in);
    }
  return k / cv::sum(k)[0];
}

// Camera: exposure (white at 80 % of full scale), shot + read noise, 8-bit sRGB, JPEG; back to linear.
cv::Mat Record(const cv::Mat& linear_rgb, int jpeg_quality, cv::RNG& rng) {
  constexpr double kFullWell = 20000, kReadNoise = 3;
  cv::Mat noise(linear_rgb.size(), CV_32FC3);
  rng.fill(noise, cv::RNG::NORMAL, 0, 1);
  cv::Mat bgr8(linear_rgb.size(), CV_8UC3);
  for (int y = 0; y < linear_rgb.rows; ++y)
    for (int x = 0; x < linear_rgb.cols; ++x) {
      const cv::Vec3f v = linear_rgb.at<cv::Vec3f>(y, x), n = noise.at<cv::Vec3f>(y, x);
      for (int c = 0; c < 3; ++c) {
        const double e = 0.8 * std::max(0.f, v[c]) * kFullWell;
        const double s =
            std::clamp((e + std::sqrt(e + kReadNoise * kReadNoise) * n[c]) / kFullWell, 0.0, 1.0);
        bgr8.at<cv::Vec3b>(y, x)[2 - c] =
            cv::saturate_cast<uint8_t>(std::lround(255 * LinearToSrgb(float(s))));
      }
    }
  if (jpeg_quality > 0) {
    std::vector<uint8_t> buf;
    cv::imencode(".jpg", bgr8, buf, {cv::IMWRITE_JPEG_QUALITY, jpeg_quality});
    bgr8 = cv::imdecode(buf, cv::IMREAD_COLOR);
  }
  cv::Mat rgb, f;
  cv::cvtColor(bgr8, rgb, cv::COLOR_BGR2RGB);
  rgb.convertTo(f, CV_32F, 1.0 / 255);
  return SrgbToLinear(f);
}

// The generator's map of one channel, frame pixel -> capture pixel:
// x_cap = c + A_c (R (x - c) + t) about the frame centre c.
cv::Matx23d TrueMap(const CaptureSpec& s, int ch, cv::Size frame) {
  const cv::Point2d c((frame.width - 1) / 2.0, (frame.height - 1) / 2.0);
  const double th = s.rotation_deg * kDeg, ct = std::cos(th), st = std::sin(th);
  const cv::Matx22d rot(ct, st, -st, ct);
  const double phi = s.lens.axis_deg * kDeg, ux = std::cos(phi), uy = -std::sin(phi);
  const double k = (s.mu[ch] - 1) / (kLensIndexYellow - 1);
  const double ma = SpectacleMagnification(s.lens.PowerAlongAxis() * k, s.vertex_m, s.distance_m);
  const double mp = SpectacleMagnification(s.lens.PowerAcrossAxis() * k, s.vertex_m, s.distance_m);
  const cv::Matx22d a(ma * ux * ux + mp * uy * uy, (ma - mp) * ux * uy, (ma - mp) * ux * uy,
                      ma * uy * uy + mp * ux * ux);
  const cv::Matx22d l = a * rot;
  const cv::Vec2d o = cv::Vec2d(c.x, c.y) + a * cv::Vec2d(s.shift.x, s.shift.y) - l * cv::Vec2d(c.x, c.y);
  return {l(0, 0), l(0, 1), o[0], l(1, 0), l(1, 1), o[1]};
}

Modelled Model(const Chart& chart, const CaptureSpec& s) {
  constexpr double kFocalPx = 1400, kPupilM = 0.004, kCameraSigmaPx = 0.7;
  // The scene in the frame: the chart, possibly smaller, on a grey wall.
  cv::Mat frame;
  if (s.chart_scale == 1) {
    frame = chart.reflectance.clone();
  } else {
    frame = cv::Mat(chart.reflectance.size(), CV_32FC1, cv::Scalar(0.35));
    cv::Mat small;
    cv::resize(chart.reflectance, small, {}, s.chart_scale, s.chart_scale, cv::INTER_AREA);
    small.copyTo(
        frame(cv::Rect(cv::Point(cvRound(s.chart_offset.x), cvRound(s.chart_offset.y)), small.size())));
  }
  const cv::Point2d c((frame.cols - 1) / 2.0, (frame.rows - 1) / 2.0);
  cv::RNG rng(s.seed);
  Modelled m;
  {
    cv::Mat ref;
    cv::GaussianBlur(frame, ref, {0, 0}, kCameraSigmaPx);
    cv::Mat rgb;
    cv::merge(std::vector<cv::Mat>{ref, ref, ref}, rgb);
    m.reference = Record(rgb, s.jpeg_quality, rng);
  }
  // Chart pose, then the lens per channel (x_cap = c + A_c (R (x - c) + t)).
  const double phi = s.lens.axis_deg * kDeg;
  const std::array<double, 2> power = {s.lens.PowerAlongAxis(), s.lens.PowerAcrossAxis()};
  std::vector<cv::Mat> channels(3);
  for (int ch = 0; ch < 3; ++ch) {
    const double k = (s.mu[ch] - 1) / (kLensIndexYellow - 1);
    const double ma = SpectacleMagnification(power[0] * k, s.vertex_m);
    const double mp = SpectacleMagnification(power[1] * k, s.vertex_m);
    const cv::Mat warp(TrueMap(s, ch, frame.size()));
    cv::Mat w;
    cv::warpAffine(frame, w, warp, frame.size(), cv::INTER_CUBIC, cv::BORDER_REPLICATE);
    // Defocus of the effective power S M (appendix A), diameter f_px A |P|.
    const cv::Mat kernel = DefocusKernel(kFocalPx * kPupilM * std::abs(power[0] * k * ma),
                                         kFocalPx * kPupilM * std::abs(power[1] * k * mp), phi);
    cv::filter2D(w, w, -1, kernel, {-1, -1}, 0, cv::BORDER_REPLICATE);
    cv::GaussianBlur(w, w, {0, 0}, kCameraSigmaPx);
    channels[ch] = w * s.gain[ch];
  }
  cv::Mat rgb;
  cv::merge(channels, rgb);
  m.capture = Record(rgb, s.jpeg_quality, rng);
  return m;
}

const Chart& TheChart() {
  static const Chart chart = DrawChart(1);
  return chart;
}

// ---- Checks --------------------------------------------------------------------------

// The acceptance figures of issue 6.
constexpr double kVertexTolM = 1e-3;   // v within 1 mm where observable
constexpr double kGainTolRel = 0.005;  // gain within 0.5 %
constexpr double kIndexTol = 0.001;    // per-channel refractive index within 0.001 ...
constexpr double kPowerTolD = 0.01;    // ... or the per-channel power within 0.01 D
constexpr double kSigmas = 3.0;        // truth within about 3 standard errors

// `index_tol`: the index form of issue 6's dispersion criterion; the power
// form (within 0.01 D) is asserted in every case.
void ExpectRecovers(const LensCalibration& r, const CaptureSpec& s, const std::string& what,
                    double index_tol = kIndexTol) {
  SCOPED_TRACE(what);
  EXPECT_TRUE(r.converged);
  EXPECT_LT(r.rms_residual_px, 0.5);  // sub-pixel centroids: far below the 1 px refusal limit
  const std::array<double, 2> power = {s.lens.PowerAlongAxis(), s.lens.PowerAcrossAxis()};
  const bool observable = std::abs(power[0]) >= 0.1 || std::abs(power[1]) >= 0.1;
  ASSERT_EQ(r.vertex_distance_m.observable, observable);
  if (observable) {
    const double err = r.vertex_distance_m.value - s.vertex_m;
    EXPECT_LT(std::abs(err), kVertexTolM);
    EXPECT_LT(std::abs(err), kSigmas * r.vertex_distance_m.std) << "std " << r.vertex_distance_m.std;
    const double strongest = std::max(std::abs(power[0]), std::abs(power[1]));
    for (int ch : {0, 2}) {
      const double ierr = r.refractive_index[ch].value - s.mu[ch];
      // The index is as good as the power it changes: through JPEG's chroma
      // coding 0.001 is reached from 1 D up; below, the alternative
      // (power within 0.01 D) is what holds.
      if (strongest >= 1.0) {
        EXPECT_LT(std::abs(ierr), index_tol) << "channel " << ch;
      }
      for (int k = 0; k < 2; ++k) {
        const double perr = r.channel_power_D[ch][k] - power[k] * (s.mu[ch] - 1) / (kLensIndexYellow - 1);
        EXPECT_LT(std::abs(perr), kPowerTolD) << "channel " << ch << " meridian " << k;
      }
      EXPECT_LT(std::abs(ierr), kSigmas * r.refractive_index[ch].std) << "channel " << ch;
    }
  }
  for (int ch = 0; ch < 3; ++ch) {
    const double gerr = r.gain[ch].value - s.gain[ch];
    EXPECT_LT(std::abs(gerr), kGainTolRel * s.gain[ch]) << "channel " << ch;
    EXPECT_LT(std::abs(gerr), kSigmas * r.gain[ch].std) << "channel " << ch << " std " << r.gain[ch].std;
  }
  // The fitted map of each channel against the generator's, at the corners:
  // green within a tenth of a pixel (3 standard errors of a 3e-5
  // magnification at 970 px are 0.09 px); red and blue within 0.25 px, adding
  // JPEG's chroma systematics (3 x 5e-5 x 970 px = 0.15 px) when present.
  for (int ch = 0; ch < 3; ++ch) {
    const double tol = (ch == 1 || s.jpeg_quality == 0) ? 0.1 : 0.25;
    for (const cv::Point2d p :
         {cv::Point2d(0, 0), cv::Point2d(1599, 0), cv::Point2d(0, 1099), cv::Point2d(1599, 1099)})
      EXPECT_LT(cv::norm(calibration::Apply(r.Geometry(ch), p) -
                         calibration::Apply(TrueMap(s, ch, {1600, 1100}), p)),
                tol)
          << "channel " << ch << " at " << p;
  }
  // Magnification of every channel and meridian against its truth.
  const double phi_k[2] = {power[0], power[1]};
  for (int ch = 0; ch < 3; ++ch)
    for (int k = 0; k < 2; ++k) {
      const double truth = SpectacleMagnification(phi_k[k] * (s.mu[ch] - 1) / (kLensIndexYellow - 1),
                                                  s.vertex_m, s.distance_m);
      EXPECT_LT(std::abs(r.magnification[ch][k].value - truth), kSigmas * r.magnification[ch][k].std + 1e-6)
          << "channel " << ch << " meridian " << k << " std " << r.magnification[ch][k].std;
    }
}

void Report(const LensCalibration& r, const CaptureSpec& s, const std::string& what) {
  double perr = 0;
  for (int ch : {0, 2})
    for (int k = 0; k < 2; ++k) {
      const double p = k == 0 ? s.lens.PowerAlongAxis() : s.lens.PowerAcrossAxis();
      if (r.vertex_distance_m.observable)
        perr =
            std::max(perr, std::abs(r.channel_power_D[ch][k] - p * (s.mu[ch] - 1) / (kLensIndexYellow - 1)));
    }
  std::printf("%-28s max channel power err %.4f D\n", what.c_str(), perr);
  std::printf(
      "%-28s v %7.3f mm (err %+.3f, std %.3f)  gain err %+.4f%% %+.4f%% %+.4f%%  "
      "mu_r err %+.5f (std %.5f)  mu_b err %+.5f (std %.5f)  rms %.3f px  n %d  blur %.1f px\n",
      what.c_str(), r.vertex_distance_m.value * 1e3, (r.vertex_distance_m.value - s.vertex_m) * 1e3,
      r.vertex_distance_m.std * 1e3, 100 * (r.gain[0].value / s.gain[0] - 1),
      100 * (r.gain[1].value / s.gain[1] - 1), 100 * (r.gain[2].value / s.gain[2] - 1),
      r.refractive_index[0].value - s.mu[0], r.refractive_index[0].std, r.refractive_index[2].value - s.mu[2],
      r.refractive_index[2].std, r.rms_residual_px, r.fiducials_matched, r.blur_px);
}

const std::array<TrialLens, 5> kTable2 = {TrialLens{0, -1, 86}, TrialLens{0, -0.5, 82},
                                          TrialLens{-0.25, -2.25, 69}, TrialLens{1, 0, 0},
                                          TrialLens{2.25, 0, 0}};

TEST(Calibration, RecoversEachTable2Lens) {
  for (size_t row = 0; row < kTable2.size(); ++row) {
    CaptureSpec s;
    s.lens = kTable2[row];
    s.shift = {6, -4};
    s.rotation_deg = 0.4;
    s.seed = 100 + row;
    const Modelled m = Model(TheChart(), s);
    const LensCalibration r = CalibrateCapture(m.reference, m.capture, s.lens);
    const std::string name = "row " + std::to_string(row + 1);
    Report(r, s, name);
    ExpectRecovers(r, s, name);
    EXPECT_TRUE(r.dispersion_resolved) << name;  // the generator's lateral colour is seen
    // Row 1 and 2 are plano along their axis: flagged, not faked.
    EXPECT_EQ(r.meridian_observable[0], row >= 2) << name;
    EXPECT_TRUE(r.meridian_observable[1]) << name;
  }
}

TEST(Calibration, StandardErrorsAreStatisticalWithoutJpeg) {
  // Without JPEG (8-bit PNG-like recording) nothing is systematic: the
  // covariance alone must cover the truth, with the JPEG floors off and the
  // lens declared square to the camera (as modelled; a cylinder's v would
  // otherwise carry its stated 3 deg tilt tolerance, 0.2 mm).
  CalibrationOptions o;
  o.jpeg_systematics = false;
  o.tilt = calibration::LensTilt{0, 0}, o.given_tilt_tolerance_deg = 0;
  for (int row : {1, 2}) {
    CaptureSpec s;
    s.lens = kTable2[row];
    s.jpeg_quality = 0;
    s.shift = {-3, 9};
    s.rotation_deg = -0.7;
    s.seed = 150 + row;
    const Modelled m = Model(TheChart(), s);
    const LensCalibration r = CalibrateCapture(m.reference, m.capture, s.lens, o);
    const std::string name = "row " + std::to_string(row + 1) + " no JPEG";
    Report(r, s, name);
    ExpectRecovers(r, s, name);
    EXPECT_LT(r.vertex_distance_m.std, 0.05e-3) << name;  // 150 dots at 0.03 px: tens of microns
  }
}

TEST(Calibration, RobustToShiftRotationAndJpeg) {
  struct Case {
    int row;
    cv::Point2d shift;
    double rotation_deg;
    int jpeg;
  };
  for (const Case& k :
       {Case{2, {20, -20}, 2.0, 90}, Case{4, {-20, 15}, -2.0, 75}, Case{0, {14, 20}, 1.5, 90}}) {
    CaptureSpec s;
    s.lens = kTable2[k.row];
    s.shift = k.shift;
    s.rotation_deg = k.rotation_deg;
    s.jpeg_quality = k.jpeg;
    s.seed = 200 + k.row;
    const Modelled m = Model(TheChart(), s);
    const LensCalibration r = CalibrateCapture(m.reference, m.capture, s.lens);
    const std::string name = "row " + std::to_string(k.row + 1) + " moved+turned";
    Report(r, s, name);
    ExpectRecovers(r, s, name);
    EXPECT_NEAR(r.rotation_deg.value, k.rotation_deg, 0.02);  // 0.02 deg = 0.3 px at 800 px: well resolved
  }
}

TEST(Calibration, ChartFillingPartOfTheFrame) {
  for (int row : {3, 2}) {
    CaptureSpec s;
    s.lens = kTable2[row];
    s.chart_scale = 0.65;         // 1040 x 715 px of a 1600 x 1100 frame
    s.chart_offset = {380, 170};  // off-centre: the optical centre is not the chart's
    s.shift = {-10, 8};
    s.rotation_deg = 1.0;
    s.seed = 300 + row;
    const Modelled m = Model(TheChart(), s);
    const LensCalibration r = CalibrateCapture(m.reference, m.capture, s.lens);
    const std::string name = "row " + std::to_string(row + 1) + " part of frame";
    Report(r, s, name);
    // The chart at 0.65 scale has dots of 5.9 px: red's index, with the JPEG
    // colour rounding undone (jpeg_colour.h), lands at -0.0011 to -0.0015 for
    // the +1 D lens over four noise seeds (1.5-2 standard errors; power error
    // 0.0025 D): the power form of the criterion holds, the index form is
    // bounded here at 0.0016.
    ExpectRecovers(r, s, name, 0.0016);
  }
}

TEST(Calibration, UsesTheChartLayout) {
  CaptureSpec s;
  s.lens = kTable2[2];
  s.seed = 400;
  s.distance_m = 7.0;  // the layout's distance_m: the calibration takes it into M
  const Modelled m = Model(TheChart(), s);
  CalibrationOptions o;
  o.layout = lgtsim::ChartLayoutFromJson(TheChart().layout);
  const LensCalibration r = CalibrateCapture(m.reference, m.capture, s.lens, o);
  Report(r, s, "row 3 with layout");
  ExpectRecovers(r, s, "with layout");
  EXPECT_EQ(r.fiducials_reference, 150);
  // Gain from the layout's 40 px white patches (a few cells each, < 200 in
  // all) and the bare paper around the ink (issue 13: enough cells that an
  // occluded patch is outvoted).
  EXPECT_GT(r.white_cells, 200);
}

TEST(Calibration, PlanoLensLeavesVertexDistanceUnobservable) {
  CaptureSpec s;
  s.lens = {0, 0, 0};
  s.shift = {5, 3};
  s.seed = 500;
  const Modelled m = Model(TheChart(), s);
  const LensCalibration r = CalibrateCapture(m.reference, m.capture, s.lens);
  EXPECT_FALSE(r.vertex_distance_m.observable);
  EXPECT_TRUE(std::isnan(r.vertex_distance_m.value));
  EXPECT_FALSE(r.refractive_index[0].observable);
  EXPECT_FALSE(r.warnings.empty());
  const nlohmann::json j = calibration::ToJson(r);
  EXPECT_TRUE(j["vertex_distance_mm"].is_null());
  EXPECT_FALSE(j["vertex_distance_observable"].get<bool>());
  for (int ch = 0; ch < 3; ++ch) {
    for (int k = 0; k < 2; ++k) EXPECT_NEAR(r.magnification[ch][k].value, 1.0, 1e-4);  // 0.07 px at 700 px
    EXPECT_NEAR(r.gain[ch].value, s.gain[ch], kGainTolRel * s.gain[ch]);
  }
}

TEST(Calibration, RefusesCaptureWithoutFiducials) {
  CaptureSpec s;
  s.lens = kTable2[3];
  const Modelled blank = Model(DrawChart(1, false), s);
  const Modelled good = Model(TheChart(), s);
  try {
    CalibrateCapture(good.reference, blank.capture, s.lens);
    ADD_FAILURE() << "a capture with no fiducials was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("fiducials"), std::string::npos) << e.what();
  }
  try {
    CalibrateCapture(blank.reference, good.capture, s.lens);
    ADD_FAILURE() << "a reference with no fiducials was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("no fiducials"), std::string::npos) << e.what();
  }
}

TEST(Calibration, RefusesCaptureOfAnotherChart) {
  CaptureSpec s;
  s.lens = kTable2[3];
  const Modelled ours = Model(TheChart(), s);
  const Modelled other = Model(DrawChart(99), s);  // same kind of chart, dots elsewhere
  try {
    CalibrateCapture(ours.reference, other.capture, s.lens);
    ADD_FAILURE() << "a capture of another chart was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("same chart"), std::string::npos) << e.what();
  }
  cv::Mat smaller;
  cv::resize(ours.capture, smaller, {800, 550});
  EXPECT_THROW(CalibrateCapture(ours.reference, smaller, s.lens), Error);
}

TEST(Calibration, ParsesTrialLens) {
  const TrialLens a = ParseTrialLens("-0.25 -2.25 69");
  EXPECT_EQ(a.sphere_D, -0.25);
  EXPECT_EQ(a.cylinder_D, -2.25);
  EXPECT_EQ(a.axis_deg, 69);
  EXPECT_EQ(ParseTrialLens("+2.25").sphere_D, 2.25);
  EXPECT_EQ(ParseTrialLens("0 -1 x 86").axis_deg, 86);
  EXPECT_THROW(ParseTrialLens("1 2"), Error);
  EXPECT_THROW(ParseTrialLens("0 -1 200"), Error);
  EXPECT_THROW(ParseTrialLens("one"), Error);
}

// ---- Captures from validate/ (issue 5's wave-optics model) ---------------------------

cv::Mat LinearFromSrgb8(const cv::Mat& rgb8) {
  cv::Mat f;
  rgb8.convertTo(f, CV_32F, 1.0 / 255);
  return SrgbToLinear(f);
}

// The decoder's colour rounding (jpeg_colour.h): a grey ramp with a faint red
// and blue cast, of under 2 levels (a blurred dot's fringe), through JPEG 90
// 4:2:0 as cv::imencode writes it. The decoded cast is off by the staircase
// round(1.402 Cr) / round(1.772 Cb); undone, it is back within the codec's
// chroma quantisation, and nearly every pixel inverts. Images that are not
// 8-bit data, and clipped pixels, are left alone.
TEST(Calibration, UndoesTheJpegDecodersColourRounding) {
  cv::Mat srgb(256, 256, CV_32FC3);
  cv::RNG rng(17);
  for (int y = 0; y < srgb.rows; ++y)
    for (int x = 0; x < srgb.cols; ++x) {
      const float g = 60 + 0.5f * x + 0.2f * y;                             // code levels
      const float cast = 1.6f * std::sin(0.05f * x) * std::cos(0.04f * y);  // |cast| < 1.6 levels
      srgb.at<cv::Vec3f>(y, x) = cv::Vec3f(g + cast, g, g - cast);
    }
  cv::Mat noisy = srgb.clone(), rgb8;
  rng.fill(noisy, cv::RNG::NORMAL, 0.0, 0.7);  // ISO 100's ~0.7 levels at the chart's white
  noisy += srgb;
  noisy.convertTo(rgb8, CV_8UC3);
  const cv::Mat decoded8 = [&] {
    cv::Mat bgr, back;
    cv::cvtColor(rgb8, bgr, cv::COLOR_RGB2BGR);
    std::vector<uchar> jpeg;
    cv::imencode(".jpg", bgr, jpeg, {cv::IMWRITE_JPEG_QUALITY, 90});
    cv::cvtColor(cv::imdecode(jpeg, cv::IMREAD_COLOR), back, cv::COLOR_BGR2RGB);
    return back;
  }();
  const calibration::JpegColourResult undone = calibration::UndoJpegColourRounding(LinearFromSrgb8(decoded8));
  EXPECT_GT(undone.undone_fraction, 0.99);
  const cv::Mat undone_code = lgtsim::LinearToSrgb(undone.linear) * 255.0;
  // The casts R - G and B - G against the 8-bit original's: least-squares
  // gain (1 = faithful). The staircase shrinks red's (round(1.402) = 1) and
  // stretches blue's (round(1.772) = 2).
  auto cast_gain = [&](const cv::Mat& img, int c) {
    double st = 0, tt = 0;
    for (int y = 0; y < srgb.rows; ++y)
      for (int x = 0; x < srgb.cols; ++x) {
        const cv::Vec3f o = srgb.at<cv::Vec3f>(y, x);
        const double truth = o[c] - o[1];
        const double got = img.type() == CV_8UC3 ? img.at<cv::Vec3b>(y, x)[c] - img.at<cv::Vec3b>(y, x)[1]
                                                 : img.at<cv::Vec3f>(y, x)[c] - img.at<cv::Vec3f>(y, x)[1];
        st += got * truth, tt += truth * truth;
      }
    return st / tt;
  };
  const double red_decoded = cast_gain(decoded8, 0), blue_decoded = cast_gain(decoded8, 2);
  const double red_undone = cast_gain(undone_code, 0), blue_undone = cast_gain(undone_code, 2);
  std::printf("fringe cast gain: red %.3f decoded, %.3f undone; blue %.3f decoded, %.3f undone\n",
              red_decoded, red_undone, blue_decoded, blue_undone);
  EXPECT_LT(std::abs(red_undone - 1), 0.5 * std::abs(red_decoded - 1));
  EXPECT_LT(std::abs(blue_undone - 1), 0.5 * std::abs(blue_decoded - 1));
  // Not 8-bit data: returned as it is.
  cv::Mat off_grid = LinearFromSrgb8(decoded8) * 1.001;
  const calibration::JpegColourResult none = calibration::UndoJpegColourRounding(off_grid);
  EXPECT_EQ(none.undone_fraction, 0.0);
  EXPECT_EQ(cv::norm(none.linear, off_grid, cv::NORM_INF), 0.0);
  // A clipped pixel (a channel at 0 or 255) is left alone.
  cv::Mat clipped(1, 1, CV_8UC3, cv::Scalar(255, 200, 100));
  const calibration::JpegColourResult c = calibration::UndoJpegColourRounding(LinearFromSrgb8(clipped));
  EXPECT_EQ(c.undone_fraction, 0.0);
  EXPECT_NEAR(c.linear.at<cv::Vec3f>(0, 0)[0], 1.0f, 1e-6);
}

TEST(Calibration, OnValidateWaveOpticsCaptures) {
  // validate's default chart (1000 x 700 px, 28 fiducials of radius 16 px,
  // f = 4649 px: defocus blur up to ~42 px across) and default camera (ISO 100
  // noise, JPEG 90), and the same camera without the JPEG step (quality 0:
  // 8-bit sRGB, lossless).
  //
  // Dispersion: the capture model has lateral colour (capture.h, step 1).
  // Issue 6's acceptance: the per-channel refractive index within 0.001 or the
  // equivalent per-channel power within 0.01 D, the truth within about 3
  // standard errors. Both images go through JPEG 90 by default. The codec
  // moves the red and blue centroids of the blurred dots by 0.03-0.25 px rms
  // relative to green (0.01-0.05 px without JPEG), partly alike over the ring;
  // the alike part comes mostly from the decoder's rounded colour conversion,
  // which the calibration undoes (calibration/jpeg_colour.h). Measured
  // through JPEG: index errors <= 6.6e-4 (1.7e-3 with the rounding left in),
  // per-channel power errors <= 0.0031 D, every index within 0.5 standard
  // errors of the truth. Without JPEG: index errors <= 2e-4, powers within
  // 0.0005 D. Both forms of the criterion hold.
  // Without JPEG the standard errors are statistical only (no systematic
  // floor; 8e-6 in M over 28 dots) while the capture model's own bilinear
  // per-channel resampling moves the dots coherently by up to ~0.02 px
  // (measured: magnification errors up to 4.8e-5, at 2.25 D); that much is
  // allowed on top of 3 standard errors.
  constexpr double kModelMagnificationFloor = 5e-5;
  const lgtsim::Chart chart = lgtsim::DrawChart(lgtsim::ChartOptions{});
  for (int quality : {90, 0}) {
    const bool jpeg = quality > 0;
    lgtsim::CameraModel camera;
    camera.focal_px = chart.layout.focal_px;
    camera.jpeg_quality = quality;
    const auto ref = lgtsim::CaptureChart(chart.image, chart.layout.distance_m, std::nullopt, camera, 11);
    CalibrationOptions o;
    o.layout = chart.layout;
    o.jpeg_systematics = jpeg;
    for (size_t row = 0; row < kTable2.size(); ++row) {
      const std::string name = "validate row " + std::to_string(row + 1) + (jpeg ? " jpeg90" : " no-jpeg");
      SCOPED_TRACE(name);
      lgtsim::TrialLens lens;
      lens.sphere_D = kTable2[row].sphere_D, lens.cylinder_D = kTable2[row].cylinder_D,
      lens.axis_deg = kTable2[row].axis_deg;
      const auto cap = lgtsim::CaptureChart(chart.image, chart.layout.distance_m, lens, camera, 20 + row);
      const LensCalibration r =
          CalibrateCapture(LinearFromSrgb8(ref.image), LinearFromSrgb8(cap.image), kTable2[row], o);
      std::printf(
          "%-28s v %7.3f mm (err %+.3f, std %.3f)  gain err %+.4f%% (std %.4f%%)  M %.6f %.6f (truth %.6f "
          "%.6f)  "
          "rms %.3f px  n %d  blur %.2f px (nominal %.2f, agrees %d)\n",
          name.c_str(), r.vertex_distance_m.value * 1e3, (r.vertex_distance_m.value - lens.vertex_m) * 1e3,
          r.vertex_distance_m.std * 1e3, 100 * (r.gain[1].value / lens.transmission - 1),
          100 * r.gain[1].std / lens.transmission, r.magnification[1][0].value, r.magnification[1][1].value,
          cap.truth["magnification_axis"].get<double>(), cap.truth["magnification_across"].get<double>(),
          r.rms_residual_px, r.fiducials_matched, r.blur_px, r.blur_expected_px, r.blur_agrees);
      EXPECT_TRUE(r.converged);
      EXPECT_TRUE(r.blur_agrees);  // the nominal lens is the true one
      const double err = r.vertex_distance_m.value - lens.vertex_m;
      EXPECT_LT(std::abs(err), kVertexTolM);
      const double sigmas = kSigmas;
      const double m_floor = jpeg ? 0.0 : kModelMagnificationFloor;
      // v from green's M (eq. 5): dv = dM / (P M^2), the floor carried along.
      const double v_floor = m_floor / std::max(std::abs(kTable2[row].PowerAlongAxis()),
                                                std::abs(kTable2[row].PowerAcrossAxis()));
      EXPECT_LT(std::abs(err), sigmas * r.vertex_distance_m.std + v_floor)
          << "std " << r.vertex_distance_m.std;
      const double truth_m[2] = {cap.truth["magnification_axis"].get<double>(),
                                 cap.truth["magnification_across"].get<double>()};
      for (int k = 0; k < 2; ++k)
        EXPECT_LT(std::abs(r.magnification[1][k].value - truth_m[k]),
                  sigmas * r.magnification[1][k].std + m_floor + 1e-6);
      for (int ch = 0; ch < 3; ++ch) {
        const double gerr = r.gain[ch].value - lens.transmission;
        EXPECT_LT(std::abs(gerr), kGainTolRel * lens.transmission) << "channel " << ch;
        EXPECT_LT(std::abs(gerr), kSigmas * r.gain[ch].std) << "channel " << ch;
      }
      // Dispersion from the capture model's lateral colour (capture.h, step 1:
      // each channel magnified by M_c = 1 / (1 - v P_c)): every channel's
      // magnification within 3 standard errors of its truth, the per-channel
      // power within 0.01 D, and where the lens has >= 1 D in a meridian the
      // refractive index within 0.001 with
      // the truth inside 3 standard errors
      // (below 1 D, row 2's 0.5 D, an index error of 0.001 is a 0.001 D power
      // error and a 4e-5 magnification change, under JPEG's chroma shifts:
      // only the power criterion applies, as in the generator's tests above).
      const double strongest =
          std::max(std::abs(kTable2[row].PowerAlongAxis()), std::abs(kTable2[row].PowerAcrossAxis()));
      for (int ch = 0; ch < 3; ++ch)
        for (int k = 0; k < 2; ++k) {
          const char* key = k == 0 ? "magnification_axis_per_channel" : "magnification_across_per_channel";
          const double truth = cap.truth[key][ch].get<double>();
          EXPECT_LT(std::abs(r.magnification[ch][k].value - truth),
                    sigmas * r.magnification[ch][k].std + m_floor + 1e-6)
              << "channel " << ch << " meridian " << k << ": " << r.magnification[ch][k].value << " truth "
              << truth << " std " << r.magnification[ch][k].std;
        }
      std::printf("%-28s mu_r %.5f (err %+.5f, std %.5f)  mu_b %.5f (err %+.5f, std %.5f)  resolved %d\n",
                  name.c_str(), r.refractive_index[0].value, r.refractive_index[0].value - kLensIndex[0],
                  r.refractive_index[0].std, r.refractive_index[2].value,
                  r.refractive_index[2].value - kLensIndex[2], r.refractive_index[2].std,
                  r.dispersion_resolved);
      for (int ch : {0, 2}) {
        const double ierr = r.refractive_index[ch].value - kLensIndex[ch];
        if (strongest >= 1.0) {
          EXPECT_LT(std::abs(ierr), kIndexTol) << "channel " << ch;
          // The model floor above, as an index: dmu = dM (mu_y - 1) / (v |P| M^2).
          const double i_floor = m_floor * (kLensIndexYellow - 1) / (lens.vertex_m * strongest);
          EXPECT_LT(std::abs(ierr), kSigmas * r.refractive_index[ch].std + i_floor) << "channel " << ch;
        }
        for (int k = 0; k < 2; ++k) {
          const double p = k == 0 ? kTable2[row].PowerAlongAxis() : kTable2[row].PowerAcrossAxis();
          const double perr = r.channel_power_D[ch][k] - p * (kLensIndex[ch] - 1) / (kLensIndexYellow - 1);
          std::printf("%-28s channel %d meridian %d power err %+.4f D\n", name.c_str(), ch, k, perr);
          EXPECT_LT(std::abs(perr), kPowerTolD) << "channel " << ch << " meridian " << k;
        }
      }
      if (strongest >= 1.0) {
        EXPECT_TRUE(r.dispersion_resolved);
      }
      // The corrections the calibration returns for table2: the fitted geometry
      // lands within a quarter pixel of the true map at the frame's corners
      // (3 standard errors of the magnification, up to ~2e-4 under the heaviest
      // blur through JPEG, are 0.12 px at the corners' 610 px, plus the
      // translation's), and the effective powers within 0.01 D of the truth.
      const lgtsim::Corrections& corr = r.corrections;
      const cv::Matx23d truth_map =
          lgtsim::MagnificationMap(truth_m[0], truth_m[1], lens.axis_deg, chart.image.size());
      for (const cv::Point2d corner :
           {cv::Point2d(0, 0), cv::Point2d(999, 0), cv::Point2d(0, 699), cv::Point2d(999, 699)})
        EXPECT_LT(cv::norm(calibration::Apply(corr.geometry, corner) - calibration::Apply(truth_map, corner)),
                  0.25);
      EXPECT_NEAR(corr.nominal_axis_D, cap.truth["nominal_effective_power_axis_D"].get<double>(), kPowerTolD);
      EXPECT_NEAR(corr.nominal_across_D, cap.truth["nominal_effective_power_across_D"].get<double>(),
                  kPowerTolD);
      for (int ch = 0; ch < 3; ++ch) {
        // Per-channel powers: the fitted indices'.
        EXPECT_NEAR(corr.power_axis_D[ch], cap.truth["effective_power_axis_D"][ch].get<double>(), kPowerTolD);
        EXPECT_NEAR(corr.power_across_D[ch], cap.truth["effective_power_across_D"][ch].get<double>(),
                    kPowerTolD);
        EXPECT_NEAR(corr.gain[ch], lens.transmission, kGainTolRel * lens.transmission);
      }
    }
  }
}

// ---- table2 with the calibration's fitted corrections (issue 6, item 3) ------------------

// Splits one CSV line.
std::vector<std::string> CsvFields(const std::string& line) {
  std::vector<std::string> f;
  std::stringstream in(line);
  for (std::string x; std::getline(in, x, ',');) f.push_back(x);
  return f;
}

// What `lgtsim table2` does by default: the calibration fits each row's
// corrections from the row's own reference and capture; table2 simulates with
// them and reports the nominal (appendix A) corrections' figures beside them.
// Row 5 (+2.25 D): v observable in both meridians.
TEST(Calibration, Table2UsesFittedCorrections) {
  lgtsim::Table2Options o;
  o.rows = {5};
  const std::vector<lgtsim::Table2Row> nominal = lgtsim::RunTable2(o);
  o.calibrate = true;
  const std::vector<lgtsim::Table2Row> rows = lgtsim::RunTable2(o);
  ASSERT_EQ(rows.size(), 1u);
  const lgtsim::Table2Row& r = rows[0];
  ASSERT_EQ(r.corrections_kind, "fitted");
  ASSERT_TRUE(r.fit.has_value());
  std::printf(
      "table2 row 5 fitted: v %.3f +- %.3f mm, gain %.4f %.4f %.4f, mu_r %.5f mu_b %.5f; CA %.5f / %.3f dB "
      "(nominal %.5f / %.3f dB), NCA %.5f / %.3f dB (nominal %.5f / %.3f dB)\n",
      r.fit->vertex_distance_m.value * 1e3, r.fit->vertex_distance_m.std * 1e3, r.corrections.gain[0],
      r.corrections.gain[1], r.corrections.gain[2], r.fit->refractive_index[0].value,
      r.fit->refractive_index[2].value, r.ca.ssim, r.ca.psnr, r.ca_nominal.ssim, r.ca_nominal.psnr,
      r.nca.ssim, r.nca.psnr, r.nca_nominal.ssim, r.nca_nominal.psnr);
  EXPECT_NE(r.corrections.source.find("calibration"), std::string::npos) << r.corrections.source;
  // Issue 6's figures on this modelled capture: v within 1 mm of the true
  // 54 mm and inside 3 standard errors, gain within 0.5 % of the 0.92 transmission.
  EXPECT_LT(std::abs(r.fit->vertex_distance_m.value - 0.054), kVertexTolM);
  EXPECT_LT(std::abs(r.fit->vertex_distance_m.value - 0.054), kSigmas * r.fit->vertex_distance_m.std);
  for (int ch = 0; ch < 3; ++ch) EXPECT_NEAR(r.corrections.gain[ch], 0.92, kGainTolRel * 0.92) << ch;
  EXPECT_TRUE(r.fit->dispersion_resolved);
  // The fitted corrections are the ones simulated (not the nominal ones), and
  // the nominal figures are exactly those of a run without the calibration.
  EXPECT_NE(r.corrections.geometry, r.nominal.geometry);
  EXPECT_EQ(r.ca_nominal.psnr, nominal[0].ca.psnr);
  EXPECT_EQ(r.nca_nominal.ssim, nominal[0].nca.ssim);
  EXPECT_NE(r.ca.psnr, r.ca_nominal.psnr);
  // Issue 5's acceptance holds with the fitted corrections too.
  EXPECT_GE(r.ca.ssim, r.paper.ssim_ca);
  EXPECT_GE(r.ca.psnr, r.paper.psnr_ca);
  EXPECT_GE(r.nca.ssim, r.paper.ssim_nca);
  EXPECT_GE(r.nca.psnr, r.paper.psnr_nca);
  // table2.csv: the required columns from the fitted corrections, then the nominal ones' and the fitted
  // values.
  const std::string csv = lgtsim::Table2Csv(rows);
  const std::vector<std::string> head = CsvFields(csv.substr(0, csv.find('\n')));
  const std::vector<std::string> line =
      CsvFields(csv.substr(csv.find('\n') + 1, csv.find('\n', csv.find('\n') + 1) - csv.find('\n') - 1));
  ASSERT_EQ(head.size(), line.size());
  const std::vector<std::string> required = {"row",     "S",       "C",        "axis",
                                             "ssim_ca", "psnr_ca", "ssim_nca", "psnr_nca"};
  EXPECT_EQ(std::vector<std::string>(head.begin(), head.begin() + 8), required);
  auto col = [&](const std::string& name) {
    const auto it = std::find(head.begin(), head.end(), name);
    EXPECT_NE(it, head.end()) << name;
    return it == head.end() ? std::string() : line[it - head.begin()];
  };
  EXPECT_EQ(col("corrections"), "fitted");
  EXPECT_NEAR(std::stod(col("v_fit_mm")), 54.0, 1.0);
  EXPECT_GT(std::stod(col("v_fit_std_mm")), 0.0);
  EXPECT_NEAR(std::stod(col("psnr_ca_nominal")), r.ca_nominal.psnr, 1e-3);  // printed to 3 decimals
  EXPECT_NEAR(std::stod(col("gain_g")), 0.92, kGainTolRel * 0.92);
  const std::string md = lgtsim::Table2Markdown(rows, o);
  EXPECT_NE(md.find("fitted / nominal"), std::string::npos);
  EXPECT_NE(md.find("Fitted by the calibration"), std::string::npos);
}

// ---- lgtsim calibrate ------------------------------------------------------------------

class CalibrateCli : public ::testing::Test {
 protected:
  fs::path dir = testing::TempDir("calibrate");
};

TEST_F(CalibrateCli, WritesJson) {
  CaptureSpec s;
  s.lens = kTable2[4];
  s.seed = 600;
  const Modelled m = Model(TheChart(), s);
  // Float TIFFs keep the modelled images as they are (already 8-bit/JPEG-recorded).
  WriteImage((dir / "ref.tif").string(), m.reference);
  WriteImage((dir / "cap.tif").string(), m.capture);
  std::ofstream((dir / "chart.json").string()) << TheChart().layout.dump();
  const fs::path out = dir / "cal.json";
  ASSERT_EQ(testing::RunLgtsim("calibrate --reference " + (dir / "ref.tif").string() + " --capture " +
                               (dir / "cap.tif").string() + " --lens \"2.25 0 0\" --layout " +
                               (dir / "chart.json").string() +
                               " --center 799.5,549.5 --jpeg-systematics on --json " + out.string()),
            0);
  std::ifstream in(out);
  const nlohmann::json j = nlohmann::json::parse(in);
  EXPECT_NEAR(j["vertex_distance_mm"].get<double>(), 54, 1.0);
  EXPECT_GT(j["vertex_distance_std_mm"].get<double>(), 0);
  EXPECT_EQ(j["magnification"].size(), 2u);
  EXPECT_NEAR(j["gain"][1].get<double>(), s.gain[1], kGainTolRel * s.gain[1]);
  EXPECT_NEAR(j["refractive_index"][0].get<double>(), s.mu[0], kIndexTol);
  EXPECT_TRUE(j["converged"].get<bool>());
  EXPECT_LT(j["rms_residual_px"].get<double>(), 0.5);
  EXPECT_TRUE(j.contains("warnings"));
}

// lgtsim table2 calibrates by default; --no-calibrate keeps the nominal corrections.
// The user's path end to end: `lgtsim chart`, `lgtsim capture` (JPEG files)
// and `lgtsim calibrate` reading them, with the JPEG treatment on by the .jpg
// extension: the files' chroma decoded as YCbCr (calibration/jpeg_colour.h's
// ReadJpegExactColour), so no decoder rounding is left to undo, and issue
// 6's figures hold for the +2.25 D lens.
TEST_F(CalibrateCli, ChartCaptureCalibrateFromJpegFiles) {
  const std::string d = dir.string();
  ASSERT_EQ(testing::RunLgtsim("chart -o " + d + "/chart.png"), 0);
  ASSERT_EQ(testing::RunLgtsim("capture --chart " + d + "/chart.png --sphere 2.25 -o " + d + "/cap.jpg"), 0);
  ASSERT_EQ(testing::RunLgtsim("calibrate --reference " + d + "/cap_reference.jpg --capture " + d +
                               "/cap.jpg --lens \"2.25 0 0\" --layout " + d + "/chart.json --json " + d +
                               "/cal.json"),
            0);
  const nlohmann::json j = lgtsim::ReadJsonFile(d + "/cal.json");
  const nlohmann::json truth = lgtsim::ReadJsonFile(d + "/cap_truth.json");
  EXPECT_EQ(j["colour_decoding"], nlohmann::json({"ycbcr", "ycbcr"}));
  EXPECT_EQ(j["jpeg_colour_undone_fraction"], nlohmann::json({0.0, 0.0}));  // nothing to undo
  // The files' quantisation tables were read (the gains' JPEG term comes from them).
  for (int i = 0; i < 2; ++i)
    for (int k = 0; k < 2; ++k) EXPECT_GT(j["jpeg_dc_steps"][i][k].get<int>(), 0) << i << " " << k;
  EXPECT_GT(j["standard_error_budget"]["gain"][2]["jpeg"].get<double>(), 0);
  const double v = j["vertex_distance_mm"].get<double>(), v_std = j["vertex_distance_std_mm"].get<double>();
  EXPECT_LT(std::abs(v - 54), 1.0);
  EXPECT_LT(std::abs(v - 54), kSigmas * v_std);
  for (int ch : {0, 2}) {
    const double mu = j["refractive_index"][ch].get<double>(),
                 std = j["refractive_index_std"][ch].get<double>();
    EXPECT_LT(std::abs(mu - kLensIndex[ch]), kIndexTol) << ch;
    EXPECT_LT(std::abs(mu - kLensIndex[ch]), kSigmas * std) << ch;
  }
  for (int ch = 0; ch < 3; ++ch)
    EXPECT_NEAR(j["gain"][ch].get<double>(), truth["lens"]["transmission"].get<double>(), kGainTolRel * 0.92)
        << ch;
}

TEST_F(CalibrateCli, Table2CalibratesByDefault) {
  for (const bool calibrate : {true, false}) {
    const fs::path out = dir / (calibrate ? "t2" : "t2n");
    ASSERT_EQ(testing::RunLgtsim("table2 --row 4 --no-images --out " + out.string() +
                                 (calibrate ? "" : " --no-calibrate")),
              0);
    std::ifstream in(out / "table2.csv");
    std::string head, line;
    std::getline(in, head);
    std::getline(in, line);
    const std::vector<std::string> h = CsvFields(head), v = CsvFields(line);
    ASSERT_EQ(h.size(), v.size());
    const size_t k = std::find(h.begin(), h.end(), "corrections") - h.begin(),
                 m = std::find(h.begin(), h.end(), "v_fit_mm") - h.begin();
    ASSERT_LT(std::max(k, m), h.size());
    EXPECT_EQ(v[k], calibrate ? "fitted" : "nominal");
    if (calibrate)
      EXPECT_NEAR(std::stod(v[m]), 54.0, 1.0);  // row 4, +1 D: v observable
    else
      EXPECT_EQ(v[m], "nan");
  }
}

TEST_F(CalibrateCli, BadInputFailsWithoutJson) {
  CaptureSpec s;
  s.lens = kTable2[4];
  const Modelled blank = Model(DrawChart(1, false), s);
  const Modelled m = Model(TheChart(), s);
  WriteImage((dir / "ref.tif").string(), m.reference);
  WriteImage((dir / "blank.tif").string(), blank.capture);
  const fs::path out = dir / "bad.json", log = dir / "log.txt";
  const std::string common =
      "calibrate --reference " + (dir / "ref.tif").string() + " --json " + out.string();
  EXPECT_NE(testing::RunLgtsim(common + " --capture " + (dir / "blank.tif").string() + " --lens \"2.25 0 0\"",
                               log.string()),
            0);
  EXPECT_FALSE(fs::exists(out));
  EXPECT_NE(
      testing::RunLgtsim(common + " --capture " + (dir / "missing.png").string() + " --lens \"2.25 0 0\"",
                         log.string()),
      0);
  EXPECT_FALSE(fs::exists(out));
  EXPECT_NE(testing::RunLgtsim(common + " --capture " + (dir / "ref.tif").string() + " --lens \"2.25 0 250\"",
                               log.string()),
            0);
  EXPECT_FALSE(fs::exists(out));
  std::ifstream in(log);
  const std::string msg((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_NE(msg.find("axis"), std::string::npos) << msg;
  for (const auto& e : fs::directory_iterator(dir))
    EXPECT_EQ(e.path().string().find("bad.json"), std::string::npos) << "left behind: " << e.path();
}

}  // namespace
}  // namespace lgtsim
