// The calibration (calibration/lens_calibration.h) on photographs with the
// nuisances real ones bring (issue 13): a chart at a finite distance, camera
// motion and scale between the shots, vignetting, radial distortion, an
// occluder, Bayer + noise + JPEG, one at a time and all together; and the
// sanity checks' warnings and refusals (wrong lens, no lens, occluded
// patches, scale ambiguity).
//
// The photographs come from tests/nuisance_camera.h, a simulator that shares
// only the optics formulas with the fit (see its header for the path). Small
// frames (900 x 630, 34 dots) keep each case near a second.
#include <OpenImageIO/imageio.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

#include "calibration/camera_optics.h"
#include "calibration/jpeg_colour.h"
#include "calibration/lens_calibration.h"
#include "core/error.h"
#include "core/image.h"
#include "nuisance_camera.h"

namespace lgtsim {
namespace {

using calibration::CalibrateCapture;
using calibration::CalibrationOptions;
using calibration::LensCalibration;
using nuisance::Camera;
using nuisance::Shot;

// The targets: v within 1 mm and 3 of its reported standard errors,
// gains within 0.5 % (linear data), per-channel power within 0.01 D.
constexpr double kVertexTolM = 1e-3, kSigmas = 3.0, kGainTolRel = 0.005, kPowerTolD = 0.01;

const TrialLens kSphere{2.25, 0, 0}, kPlus1{1, 0, 0}, kCylinder{-0.25, -2.25, 69}, kCylinderRow1{0, -1, 86};

struct Case {
  Camera camera;
  Shot capture;
  uint64_t reference_seed = 5;
};

struct Result {
  LensCalibration fit;
  Shot truth;
  Camera camera;
};

const lgtsim::Chart& HiChart(const Camera& cam) {
  static const lgtsim::Chart chart = nuisance::HighResolutionChart(Camera{});
  Require(cam.frame == Camera{}.frame && cam.focal_px == Camera{}.focal_px &&
              cam.distance_m == Camera{}.distance_m,
          "the test's chart is drawn for the default frame");
  return chart;
}

// A JPEG camera's files are read as `lgtsim calibrate` reads .jpg files
// (calibration/jpeg_colour.h: the coefficients decoded in floating point,
// with the files' quantisation tables); else the 8-bit frames as decoded.
cv::Mat Shoot(const lgtsim::Chart& chart, const Camera& cam, const Shot& shot, CalibrationOptions& o,
              int which) {
  if (cam.jpeg_quality == 0) return nuisance::Photograph(chart, cam, shot);
  calibration::JpegDecoded d =
      calibration::DecodeJpegExactColour(nuisance::PhotographJpeg(chart, cam, shot), "the nuisance JPEG");
  o.jpeg_quantisation[which] = d.quantisation;
  o.undo_jpeg_colour = false;  // nothing rounded to undo
  return d.linear;
}

void PrintFit(const LensCalibration& f, const Case& k, const std::string& name);

Result Calibrate(const Case& k, CalibrationOptions o = {}, const std::string& name = "") {
  Shot ref;
  ref.seed = k.reference_seed;
  const lgtsim::Chart& chart = HiChart(k.camera);
  const cv::Mat reference = Shoot(chart, k.camera, ref, o, 0);
  const cv::Mat capture = Shoot(chart, k.camera, k.capture, o, 1);
  if (!o.layout) o.layout = nuisance::FrameLayout(chart.layout, k.camera);
  o.jpeg_systematics = k.camera.jpeg_quality > 0;
  Result r{CalibrateCapture(reference, capture, *k.capture.lens, o), k.capture, k.camera};
  PrintFit(r.fit, k, name);
  return r;
}

void PrintFit(const LensCalibration& f, const Case& k, const std::string& name) {
  const TrialLens& nominal = *k.capture.lens;
  const calibration::ErrorBudget& vb = f.vertex_distance_m.budget;
  std::printf(
      "%-26s v budget (mm): stat %.3f scale %.3f dist %.3f vign %.3f jpeg %.3f tilt %.3f; gain std %.3f%% "
      "%.3f%% "
      "%.3f%% (quant %.3f%%, vign %.3f%%, jpeg %.3f%%); k1 %.4f +- kappa %.5f\n",
      name.c_str(), vb.statistical * 1e3, vb.camera_scale * 1e3, vb.distortion * 1e3, vb.vignetting * 1e3,
      vb.jpeg * 1e3, vb.tilt * 1e3, 100 * f.gain[0].std / f.gain[0].value,
      100 * f.gain[1].std / f.gain[1].value, 100 * f.gain[2].std / f.gain[2].value,
      100 * f.gain[2].budget.quantisation / f.gain[2].value,
      100 * f.gain[2].budget.vignetting / f.gain[2].value, 100 * f.gain[2].budget.jpeg / f.gain[2].value,
      f.distortion_k1, f.distortion.std);
  if (f.distortion.observable)
    std::printf("%-26s k2 %.4f (kappa2 %.5f +- %.5f)\n", name.c_str(), f.distortion_k2,
                f.distortion_kappa2.value, f.distortion_kappa2.std);
  std::printf(
      "%-26s v %.3f mm (err %+.3f, std %.3f)  gain err %+.3f%% %+.3f%% %+.3f%%  n %d  rms %.3f  "
      "scale %.5f +- %.5f  blur %.2f (nominal %.2f)  warnings %zu\n",
      name.c_str(), f.vertex_distance_m.value * 1e3, (f.vertex_distance_m.value - nominal.vertex_m) * 1e3,
      f.vertex_distance_m.std * 1e3,
      100 * (f.gain[0].value / (k.capture.transmission[0] * k.capture.white_balance[0]) - 1),
      100 * (f.gain[1].value / (k.capture.transmission[1] * k.capture.white_balance[1]) - 1),
      100 * (f.gain[2].value / (k.capture.transmission[2] * k.capture.white_balance[2]) - 1),
      f.fiducials_matched, f.rms_residual_px, f.camera_scale.value, f.camera_scale.std, f.blur_px,
      f.blur_expected_px, f.warnings.size());
  for (const std::string& w : f.warnings) std::printf("    warning: %s\n", w.c_str());
  if (f.tone_curve_fitted)
    std::printf("    tone curve: log u = %.4f L + %.4f L^2 (rms %.4f)\n", f.tone_curve[0], f.tone_curve[1],
                f.tone_curve_rms);
}

// Every reported standard error is its budget's root sum of squares, each
// term finite and >= 0 (1e-12 relative: the same arithmetic).
void ExpectBudget(const calibration::Estimate& e, const std::string& what) {
  const calibration::ErrorBudget& b = e.budget;
  for (double t : {b.statistical, b.camera_scale, b.distortion, b.vignetting, b.quantisation, b.jpeg,
                   b.tone_curve, b.exposure, b.tilt}) {
    EXPECT_TRUE(std::isfinite(t)) << what;
    EXPECT_GE(t, 0) << what;
  }
  EXPECT_NEAR(e.std, b.Total(), 1e-12 * b.Total()) << what;
}

void ExpectRecovers(const Result& r, const std::string& what, bool linear_data = true) {
  SCOPED_TRACE(what);
  const LensCalibration& f = r.fit;
  ExpectBudget(f.vertex_distance_m, "v");
  for (int ch = 0; ch < 3; ++ch) {
    ExpectBudget(f.gain[ch], "gain");
    for (int k = 0; k < 2; ++k) ExpectBudget(f.magnification[ch][k], "magnification");
  }
  const TrialLens lens = *nuisance::SeenLens(r.truth);  // tilted when the shot is
  EXPECT_TRUE(f.converged);
  ASSERT_TRUE(f.vertex_distance_m.observable);
  const double err = f.vertex_distance_m.value - lens.vertex_m;
  EXPECT_LT(std::abs(err), kVertexTolM);
  if (f.camera_scale.observable) {
    EXPECT_LT(std::abs(err), kSigmas * f.vertex_distance_m.std) << "std " << f.vertex_distance_m.std;
  } else {  // a sphere: within 3 SE of the interval its camera-scale tolerance allows
    const double lo = f.vertex_interval_m[0], hi = f.vertex_interval_m[1];
    EXPECT_LT(std::max({0.0, lo - lens.vertex_m, lens.vertex_m - hi}), kSigmas * f.vertex_distance_m.std)
        << "interval " << lo << " .. " << hi << " std " << f.vertex_distance_m.std;
  }
  // Gains within 0.5 % (the target) on linear data, and through
  // JPEG at quality >= 85 decoded from the coefficients in floating point
  // (jpeg_colour.h): what is left there is the DC quantisation of each
  // shot's flat white (Y and chroma means within q / 8 levels, the same in
  // every block), which its JPEG term bounds (rms 0.52 % for blue at q85,
  // worst bin position 0.9 %); measured here up to 0.46 % (blue, q85,
  // ISO 100) and 0.14 % (Bayer, ISO 400), where libjpeg's 8-bit YCbCr and
  // rounded RGB left up to 0.62 %. Lower qualities: 3 standard errors only.
  const double gain_tol = kGainTolRel;
  for (int ch = 0; ch < 3; ++ch) {
    // A white-balance change multiplies a channel as the lens's transmission
    // does (both act on the raw values): the gain measured is their product.
    const double g = r.truth.transmission[ch] * r.truth.white_balance[ch];
    if (linear_data) {
      EXPECT_LT(std::abs(f.gain[ch].value - g), gain_tol * g) << "channel " << ch;
    }
    EXPECT_LT(std::abs(f.gain[ch].value - g), kSigmas * f.gain[ch].std) << "channel " << ch;
    for (int k = 0; k < 2; ++k) {
      const double p = k == 0 ? lens.PowerAlongAxis() : lens.PowerAcrossAxis();
      EXPECT_LT(std::abs(f.channel_power_D[ch][k] - ChromaticPower(p, r.truth.mu[ch])), kPowerTolD)
          << "channel " << ch << " meridian " << k;
    }
  }
}

Case Basic(const TrialLens& lens, uint64_t seed) {
  Case k;
  k.capture.lens = lens;
  k.capture.seed = seed;
  return k;
}

// ---- 1. Finite chart distance -----------------------------------------------------------

TEST(CaptureNuisance, ChartAtFiniteDistance) {
  // The chart at 3 m: eq. 5 would leave v short by v^2 / d = 1.0 mm; the
  // layout's distance_m takes it into M = 1 / (1 - v P (1 - v / d)).
  for (const TrialLens& lens : {kSphere, kCylinder}) {
    const Result r = Calibrate(Basic(lens, 11), {}, "3 m");
    ExpectRecovers(r, "chart at 3 m");
    EXPECT_EQ(r.fit.chart_distance_m, 3.0);
  }
  // Without the distance (no layout distance, no option) the bias is there
  // and a warning says so.
  Case k = Basic(kSphere, 12);
  CalibrationOptions o;
  o.layout = nuisance::FrameLayout(HiChart(k.camera).layout, k.camera);
  o.layout->distance_m = 0;
  const Result r = Calibrate(k, o, "3 m, distance unknown");
  EXPECT_NEAR(r.fit.vertex_distance_m.value, 0.054 - 0.054 * 0.054 / 3, 0.3e-3);  // v^2 / d = 0.97 mm short
  bool warned = false;
  for (const std::string& w : r.fit.warnings)
    warned = warned || w.find("distance is not known") != std::string::npos;
  EXPECT_TRUE(warned);
}

bool Warned(const LensCalibration& f, const std::string& text) {
  for (const std::string& w : f.warnings)
    if (w.find(text) != std::string::npos) return true;
  return false;
}

// ---- 2. Sanity checks --------------------------------------------------------------------

TEST(CaptureNuisance, WrongNominalLensIsWarnedOrRefused) {
  // Truth +1 D, given as +2.25 D: the magnification alone fits v = 25 mm;
  // the blur (4.2 px radius against the 9.6 px +2.25 D would give) says the
  // lens is not the nominal one.
  Case k = Basic(kPlus1, 21);
  Shot ref;
  ref.seed = 5;
  const lgtsim::Chart& chart = HiChart(k.camera);
  const cv::Mat reference = nuisance::Photograph(chart, k.camera, ref);
  const cv::Mat capture = nuisance::Photograph(chart, k.camera, k.capture);
  CalibrationOptions o;
  o.layout = nuisance::FrameLayout(chart.layout, k.camera);
  o.jpeg_systematics = false;  // 8-bit, no JPEG
  const LensCalibration wrong = CalibrateCapture(reference, capture, kSphere, o);
  EXPECT_FALSE(wrong.blur_agrees);
  EXPECT_TRUE(Warned(wrong, "disagrees with the nominal lens's defocus"));
  const LensCalibration right = CalibrateCapture(reference, capture, kPlus1, o);
  EXPECT_TRUE(right.blur_agrees) << right.blur_px << " vs " << right.blur_expected_px;
  EXPECT_FALSE(Warned(right, "disagrees with the nominal lens's defocus"));
  o.strict_blur = true;
  try {
    CalibrateCapture(reference, capture, kSphere, o);
    ADD_FAILURE() << "a wrong nominal lens was accepted with strict_blur";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("--strict"), std::string::npos) << e.what();
  }
  EXPECT_NO_THROW(CalibrateCapture(reference, capture, kPlus1, o));
}

TEST(CaptureNuisance, ReferenceGivenAsCaptureIsRefused) {
  Case k = Basic(kSphere, 22);
  Shot ref, ref2;
  ref.seed = 5, ref2.seed = 6;  // two photographs without the lens
  const lgtsim::Chart& chart = HiChart(k.camera);
  CalibrationOptions o;
  o.layout = nuisance::FrameLayout(chart.layout, k.camera);
  const cv::Mat a = nuisance::Photograph(chart, k.camera, ref),
                b = nuisance::Photograph(chart, k.camera, ref2);
  for (const cv::Mat* capture : {&a, &b}) {
    try {
      CalibrateCapture(a, *capture, kSphere, o);
      ADD_FAILURE() << "a capture without the lens was accepted";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("without the lens"), std::string::npos) << e.what();
    }
  }
}

TEST(CaptureNuisance, ChannelDisagreementOnlyWhenItMeansSomething) {
  // Clean captures of the paper's dispersion: no disagreement warning.
  const Result clean = Calibrate(Basic(kSphere, 23), {}, "clean");
  EXPECT_FALSE(Warned(clean.fit, "disagree with one lens"));
  EXPECT_FALSE(clean.fit.white_balance_change_suspected);  // the paper's transmissions: blue / green 0.986
  const Result cyl = Calibrate(Basic(kCylinder, 24), {}, "clean cylinder");
  EXPECT_FALSE(Warned(cyl.fit, "disagree with one lens"));
  // Red magnified by another 0.2 % in both meridians: no red index explains
  // a cylinder's two meridians at once (chi2 far beyond its 0.1 % tail).
  Case odd = Basic(kCylinder, 25);
  odd.capture.channel_scale = {1.002, 1, 1};
  const Result r = Calibrate(odd, {}, "red off by 0.2 %");
  EXPECT_TRUE(Warned(r.fit, "disagree with one lens"));
}

// ---- 4. Camera motion between the shots ------------------------------------------------

TEST(CaptureNuisance, CameraScaleFittedForACylinder) {
  // The 0.3 % scale change with 0.5 deg and 3 px: a cylinder's
  // meridians tell it from the lens; a plano meridian (row 1's 0 / -1 D) too.
  for (const TrialLens& lens : {kCylinder, kCylinderRow1}) {
    Case k = Basic(lens, 51);
    k.capture.camera_scale = 1.003, k.capture.camera_rotation_deg = 0.5, k.capture.camera_shift = {3, -2};
    k.capture.optical_centre_offset = {0, 0};
    const Result r = Calibrate(k, {}, "scale 0.3 %, cylinder");
    ExpectRecovers(r, "scale 0.3 %, cylinder");
    EXPECT_TRUE(r.fit.camera_scale.observable);
    EXPECT_LT(std::abs(r.fit.camera_scale.value - 1.003), kSigmas * r.fit.camera_scale.std + 1e-6);
    EXPECT_NEAR(r.fit.rotation_deg.value, 0.5, 0.02);
    EXPECT_FALSE(Warned(r.fit, "cannot be told from a change of the camera's scale"));
  }
}

TEST(CaptureNuisance, CameraScaleAmbiguityForASphere) {
  // A sphere: only s M is seen. Within the stated tolerance (0.04 % against
  // 0.05 %) v is recovered within its standard error, which carries it
  // (0.2 mm at 2.25 D); the warning says so.
  Case k = Basic(kSphere, 52);
  k.capture.camera_scale = 1.0004, k.capture.camera_rotation_deg = 0.5, k.capture.camera_shift = {3, -2};
  const Result r = Calibrate(k, {}, "scale 0.04 %, sphere");
  ExpectRecovers(r, "scale 0.04 %, sphere");
  EXPECT_FALSE(r.fit.camera_scale.observable);
  // The tolerance's interval (0.2 mm each side at 2.25 D), not in the standard error (the centroids').
  EXPECT_GT(r.fit.vertex_interval_m[1] - r.fit.vertex_interval_m[0], 0.2e-3);
  EXPECT_LT(r.fit.vertex_distance_m.std, 0.1e-3);
  EXPECT_TRUE(Warned(r.fit, "cannot be told from a change of the camera's scale"));
  // The 0.3 %: v is off by ~1.2 mm and the warning is what says why.
  Case big = k;
  big.capture.camera_scale = 1.003;
  const Result b = Calibrate(big, {}, "scale 0.3 %, sphere");
  EXPECT_GT(std::abs(b.fit.vertex_distance_m.value - 0.054), 1e-3);
  EXPECT_TRUE(Warned(b.fit, "cannot be told from a change of the camera's scale"));
  EXPECT_TRUE(Warned(b.fit, "focus breathing"));  // the cause named
  EXPECT_TRUE(Warned(b.fit, "zoom creep"));
}

// ---- 6. Camera optics ------------------------------------------------------------------

TEST(CaptureNuisance, RadialDistortionWithAnOpenCvCameraModel) {
  // k1 = -0.05 and k2 = +0.05 over a 1000 px focal length: 8 and 2.5 px at
  // the frame's corners. The camera model as cv::FileStorage writes
  // cv::calibrateCamera's result (YAML and JSON), read back and used to
  // undistort both shots.
  for (const char* ext : {".yml", ".json"}) {
    Case k = Basic(kCylinder, 61);
    k.camera.k1 = -0.05, k.camera.k2 = 0.05;
    const std::string path =
        (std::filesystem::temp_directory_path() / (std::string("lgtsim_camera") + ext)).string();
    nuisance::WriteOpenCvCamera(path, k.camera);
    CalibrationOptions o;
    o.camera = calibration::ReadCameraOptics(path);
    std::filesystem::remove(path);
    EXPECT_NEAR(o.camera->distortion[0], -0.05, 1e-12);
    EXPECT_NEAR(o.camera->distortion[1], 0.05, 1e-12);
    const Result r = Calibrate(k, o, std::string("k1, k2, camera model ") + ext);
    ExpectRecovers(r, std::string("distortion with the camera model ") + ext);
    EXPECT_TRUE(r.fit.undistorted);
  }
  EXPECT_THROW(calibration::ReadCameraOptics("/nonexistent/camera.yml"), Error);
}

TEST(CaptureNuisance, RadialDistortionFittedWithoutACameraModel) {
  // The same k1 = -0.05 and no camera model: step 2 fits kappa about the
  // image centre; its share of v's standard error is the distortion term.
  // k1 within 0.01 of the truth: a 0.01 error moves the corner dots by 1.6 px
  // against the reference's, some 100 of the fit's standard errors of kappa
  // (measured 0.0015-0.003 in k1).
  for (const TrialLens& lens : {kSphere, kCylinder}) {
    Case k = Basic(lens, 62);
    k.camera.k1 = -0.05;
    const Result r = Calibrate(k, {}, "k1 -0.05, fitted");
    ExpectRecovers(r, "distortion fitted");
    EXPECT_TRUE(r.fit.distortion.observable);
    EXPECT_NEAR(r.fit.distortion_k1, -0.05, 0.01);
    EXPECT_GT(r.fit.vertex_distance_m.budget.distortion, 0);
  }
}

TEST(CaptureNuisance, RadialDistortionWithK2FittedWithoutACameraModel) {
  // A realistic wide-angle camera: k1 = -0.05 and k2 = +0.05 over a 1000 px
  // focal length (k2 alone moves the corners by 2.5 px, k1 by 8 px). With
  // k1 alone fitted the cylinder's v was 0.025 mm off at 3.6 of its
  // standard errors (0.007 mm); with kappa2 fitted too, 0.001 mm. k2 within
  // 0.015: kappa2 converts to OpenCV's k2 to the fourth power of r only
  // (measured 0.055 and 0.057, kappa2's standard error 0.002 in k2).
  for (const TrialLens& lens : {kSphere, kCylinder}) {
    Case k = Basic(lens, 64);
    k.camera.k1 = -0.05, k.camera.k2 = 0.05;
    const Result r = Calibrate(k, {}, "k1 -0.05 k2 +0.05, fitted");
    ExpectRecovers(r, "k1 and k2 fitted");
    EXPECT_TRUE(r.fit.distortion.observable);
    EXPECT_NEAR(r.fit.distortion_k1, -0.05, 0.01);
    EXPECT_NEAR(r.fit.distortion_k2, 0.05, 0.015);
    EXPECT_GT(r.fit.distortion_kappa2.std, 0);
  }
}

TEST(CaptureNuisance, NoiselessEightBitGainsCarryTheirQuantisation) {
  // No noise: every white cell of a shot has the same 8-bit level, whose
  // rounding (up to half a level, 0.7 % of this white, in each shot) no
  // averaging removes, so these are not linear data at the 0.5 % level and
  // only |error| <= 3 SE is asserted for the gains (measured: green +0.59 %
  // against an SE of 0.41 %); the quantisation term carries it (and vanishes
  // with ISO 100's noise of 0.6 levels: exp(-2 pi^2 0.36) = 8e-4).
  Case k = Basic(kSphere, 63);
  k.camera.noise = false;
  const Result r = Calibrate(k, {}, "noiseless 8-bit");
  ExpectRecovers(r, "noiseless", /*linear_data=*/false);
  for (int ch = 0; ch < 3; ++ch) EXPECT_GT(r.fit.gain[ch].budget.quantisation, 0.001 * r.fit.gain[ch].value);
  const Result noisy = Calibrate(Basic(kSphere, 63), {}, "ISO 100");
  for (int ch = 0; ch < 3; ++ch)
    EXPECT_LT(noisy.fit.gain[ch].budget.quantisation, 1e-4 * noisy.fit.gain[ch].value);
  // The JSON carries every budget.
  const nlohmann::json j = calibration::ToJson(r.fit);
  for (const char* term :
       {"statistical", "camera_scale", "distortion", "vignetting", "quantisation", "jpeg"}) {
    EXPECT_TRUE(j["standard_error_budget"]["vertex_distance_mm"].contains(term)) << term;
    EXPECT_TRUE(j["standard_error_budget"]["gain"][2].contains(term)) << term;
  }
}

// ---- Tone curve and white balance -------------------------------------------------------

TEST(CaptureNuisance, ToneCurveFromTheStepWedgeAndAWhiteBalanceChange) {
  // The camera's curve is a power law code = l^(1 / 2.8), not sRGB, and its
  // white balance changes between the shots by (+3 %, 0, -4 %). The chart's
  // step wedge gives the curve; the white balance cannot be told from the
  // lens's transmission (both multiply the raw values), so the gain measured
  // is their product, within 0.5 %.
  for (const TrialLens& lens : {kSphere, kCylinder}) {
    Case k = Basic(lens, 91);
    k.camera.tone_gamma = 2.8;
    k.capture.white_balance = {1.03, 1.0, 0.96};
    const Result r = Calibrate(k, {}, "tone 2.8 + white balance");
    ExpectRecovers(r, "tone curve and white balance");
    EXPECT_TRUE(r.fit.tone_curve_fitted);
    // The change is detected by its colour (blue / green 0.946 against a
    // clear lens's 1 +- 2.5 %) and reported.
    EXPECT_TRUE(r.fit.white_balance_change_suspected);
    EXPECT_TRUE(Warned(r.fit, "white-balance change between the shots"));
    // Without the wedge in the layout the curve stays sRGB's and the gains
    // are off by more than 1 % (measured 1.2-1.3 %): what the wedge is for.
    CalibrationOptions o;
    o.layout = nuisance::FrameLayout(HiChart(k.camera).layout, k.camera);
    o.layout->grey_steps.clear();
    const Result n = Calibrate(k, o, "tone 2.8, no wedge");
    EXPECT_FALSE(n.fit.tone_curve_fitted);
    EXPECT_GT(std::abs(n.fit.gain[1].value / (k.capture.transmission[1] * k.capture.white_balance[1]) - 1),
              0.01);
  }
}

// ---- Bayer, noise, JPEG; and every nuisance at once --------------------------------------

TEST(CaptureNuisance, BayerNoiseJpegAndEverythingTogether) {
  // An RGGB mosaic with OpenCV's demosaic, ISO 400 noise (5000 e- full well),
  // JPEG 85, a decentred lens (6, -4 px).
  Case k = Basic(kCylinder, 71);
  k.camera.bayer = true, k.camera.full_well_e = 5000, k.camera.jpeg_quality = 85;
  k.capture.optical_centre_offset = {6, -4};
  ExpectRecovers(Calibrate(k, {}, "bayer + ISO 400 + JPEG 85"), "bayer + noise + jpeg");
  // All at once, at realistic settings: the cylinder fits the camera's 0.3 %
  // scale change; a sphere's must stay within the stated 0.05 % (0.04 %).
  for (const TrialLens& lens : {kCylinder, kSphere}) {
    Case all = k;
    all.capture.lens = lens;
    all.capture.seed = 72;
    all.camera.vignetting_px = 1100, all.camera.k1 = -0.05;
    all.capture.camera_scale = lens.cylinder_D != 0 ? 1.003 : 1.0004;
    all.capture.camera_rotation_deg = 0.5, all.capture.camera_shift = {3, -2};
    all.capture.occluder = cv::Rect(700, 120, 115, 400);
    all.camera.tone_gamma = 2.8, all.capture.white_balance = {1.03, 1.0, 0.96};
    const std::string path = (std::filesystem::temp_directory_path() / "lgtsim_camera_all.yml").string();
    nuisance::WriteOpenCvCamera(path, all.camera);
    CalibrationOptions o;
    o.camera = calibration::ReadCameraOptics(path);
    std::filesystem::remove(path);
    const Result r = Calibrate(all, o, lens.cylinder_D != 0 ? "everything, cylinder" : "everything, sphere");
    ExpectRecovers(r, "everything together");
    EXPECT_TRUE(Warned(r.fit, "disagree with the rest"));  // the occluder said
  }
}

// ---- 3. Robust gains and occluded dots ---------------------------------------------------

TEST(CaptureNuisance, OccluderOverWhitePatchesAndADot) {
  // A dark bar down the chart's right side in the capture only: over the two
  // right-hand white patches (x 729-783 px of the frame) and the paper around
  // them, and its edge through the right-hand column of dots (x = 810).
  Case k = Basic(kSphere, 31);
  k.capture.occluder = cv::Rect(700, 120, 115, 400);
  const Result r = Calibrate(k, {}, "occluder");
  ExpectRecovers(r, "occluder");
  EXPECT_GT(r.fit.white_cells_rejected, 10);
  EXPECT_TRUE(Warned(r.fit, "disagree with the rest"));
  EXPECT_GT(r.fit.fiducials_lost, 0);  // the column under the bar and the dots its edge cuts
  EXPECT_TRUE(Warned(r.fit, "left out, not centroided"));
  // Without the occluder nothing is rejected.
  const Result clean = Calibrate(Basic(kSphere, 31), {}, "no occluder");
  EXPECT_EQ(clean.fit.white_cells_rejected, 0);
  EXPECT_EQ(clean.fit.fiducials_lost, 0);
  // Most of the white area covered: too few cells agree, the gain is not reported.
  Case most = Basic(kSphere, 32);
  most.capture.occluder = cv::Rect(0, 0, 900, 400);
  CalibrationOptions o;
  try {
    const Result m = Calibrate(most, o, "mostly occluded");
    EXPECT_FALSE(m.fit.gain[0].observable);
    EXPECT_TRUE(Warned(m.fit, "too few white cells agree"));
  } catch (const Error& e) {  // or too few dots left to fit at all
    EXPECT_NE(std::string(e.what()).find("fiducials"), std::string::npos) << e.what();
  }
}

// ---- 5. Vignetting ---------------------------------------------------------------------

TEST(CaptureNuisance, Vignetting) {
  // cos^4 falloff to 0.65 at the corners of the frame, same in both shots.
  for (const TrialLens& lens : {kSphere, kCylinder}) {
    Case k = Basic(lens, 41);
    k.camera.vignetting_px = 1100;
    const Result r = Calibrate(k, {}, "vignetting");
    ExpectRecovers(r, "vignetting");
    EXPECT_TRUE(r.fit.falloff_fitted);
    EXPECT_NEAR(r.fit.falloff_corner, 0.65, 0.05);
    EXPECT_EQ(r.fit.fiducials_lost, 0);  // a ramp is not an occluder
    EXPECT_EQ(r.fit.white_cells_rejected, 0);
  }
}

// ---- 8. JPEG: the gains' term from the files' own quantisation tables ---------------------

TEST(CaptureNuisance, JpegGainTermFromTheFilesQuantisationTables) {
  // The same exposures (and noise) coded at quality 95, 85 and 60 (libjpeg's
  // tables: DC steps 2, 5 and 13 / 14): the gains' JPEG term, from each
  // file's tables, grows as the quality falls, and covers the error (3 SE).
  // Two seeds; a cylinder with the paper's transmissions.
  const Camera cam;
  const lgtsim::Chart& chart = HiChart(cam);
  const std::array<int, 3> qualities = {95, 85, 60};
  double worst_q85 = 0;
  for (const uint64_t seed : {101, 102}) {
    Case k = Basic(kCylinder, seed);
    Shot ref;
    ref.seed = seed + 50;
    const std::vector<cv::Mat> e_ref = nuisance::Exposure(chart, cam, ref),
                               e_cap = nuisance::Exposure(chart, cam, k.capture);
    const cv::Mat ref8 = nuisance::EightBitFrame(e_ref, cam, ref),
                  cap8 = nuisance::EightBitFrame(e_cap, cam, k.capture);
    std::array<double, 3> previous{};
    for (const int q : qualities) {
      CalibrationOptions o;
      o.layout = nuisance::FrameLayout(chart.layout, cam);
      o.jpeg_systematics = true, o.undo_jpeg_colour = false;
      const calibration::JpegDecoded r = calibration::DecodeJpegExactColour(nuisance::JpegFile(ref8, q),
                                                                            "ref"),
                                     c = calibration::DecodeJpegExactColour(nuisance::JpegFile(cap8, q),
                                                                            "cap");
      o.jpeg_quantisation = {r.quantisation, c.quantisation};
      Case kq = k;
      kq.camera.jpeg_quality = q;
      const Result res{CalibrateCapture(r.linear, c.linear, *k.capture.lens, o), k.capture, kq.camera};
      PrintFit(res.fit, kq, "JPEG q" + std::to_string(q) + " seed " + std::to_string(seed));
      std::printf("    DC steps luma %d chroma %d; gain JPEG term %.3f%% %.3f%% %.3f%%\n",
                  r.quantisation.luma_dc, r.quantisation.chroma_dc,
                  100 * res.fit.gain[0].budget.jpeg / res.fit.gain[0].value,
                  100 * res.fit.gain[1].budget.jpeg / res.fit.gain[1].value,
                  100 * res.fit.gain[2].budget.jpeg / res.fit.gain[2].value);
      ExpectRecovers(res, "JPEG q" + std::to_string(q), /*linear_data=*/q >= 85);
      for (int ch = 0; ch < 3; ++ch) {
        const double term = res.fit.gain[ch].budget.jpeg;
        EXPECT_GT(term, previous[ch]) << "quality " << q << " channel " << ch;
        previous[ch] = term;
        const double g = k.capture.transmission[ch];
        if (q == 85) worst_q85 = std::max(worst_q85, std::abs(res.fit.gain[ch].value / g - 1));
      }
      EXPECT_EQ(res.fit.jpeg_dc_steps[1][0], c.quantisation.luma_dc);
    }
  }
  std::printf("JPEG q85 (coefficients decoded in floating point): worst gain error %.3f%%\n",
              100 * worst_q85);
}

// ---- 8. JPEG chroma as coded -----------------------------------------------------------

// `linear` as 8-bit sRGB through OpenCV's JPEG encoder (quality 85) into `path`.
void WriteJpeg(const std::string& path, const cv::Mat& linear) {
  cv::Mat bgr8;
  cv::cvtColor(EncodeEightBit(linear), bgr8, cv::COLOR_RGB2BGR);
  ASSERT_TRUE(cv::imwrite(path, bgr8, {cv::IMWRITE_JPEG_QUALITY, 85}));
}

// An RGB decoder other than libjpeg's: the same YCbCr, the conversion
// truncated instead of rounded (an integer decoder without libjpeg's ONE_HALF).
cv::Mat TruncatingDecoder(const cv::Mat& exact_linear) {
  cv::Mat code = LinearToSrgb(exact_linear) * 255.0, eight;
  for (int y = 0; y < code.rows; ++y)
    for (int x = 0; x < code.cols; ++x)
      for (int c = 0; c < 3; ++c)
        code.at<cv::Vec3f>(y, x)[c] = std::floor(code.at<cv::Vec3f>(y, x)[c] + 1e-3f);
  code.convertTo(eight, CV_8UC3);
  return DecodeEightBit(eight);
}

TEST(CaptureNuisance, JpegChromaIsDecodedAsCodedWhateverTheRgbDecoder) {
  Case k = Basic(kCylinder, 81);
  Shot ref;
  ref.seed = 5;
  const lgtsim::Chart& chart = HiChart(k.camera);
  const auto dir = std::filesystem::temp_directory_path();
  const std::string rp = (dir / "lgtsim_nuisance_ref.jpg").string(),
                    cp = (dir / "lgtsim_nuisance_cap.jpg").string();
  WriteJpeg(rp, nuisance::Photograph(chart, k.camera, ref));
  WriteJpeg(cp, nuisance::Photograph(chart, k.camera, k.capture));
  // The YCbCr path, and libjpeg's RGB (OpenCV's imread) with its rounding undone.
  const calibration::JpegDecoded ref_file = calibration::ReadJpegExactColour(rp),
                                 cap_file = calibration::ReadJpegExactColour(cp);
  const cv::Mat &ref_ycc = ref_file.linear, &cap_ycc = cap_file.linear;
  auto libjpeg_rgb = [](const std::string& path) {
    cv::Mat rgb8;
    cv::cvtColor(cv::imread(path, cv::IMREAD_COLOR), rgb8, cv::COLOR_BGR2RGB);
    return DecodeEightBit(rgb8);
  };
  const cv::Mat ref_rgb = libjpeg_rgb(rp), cap_rgb = libjpeg_rgb(cp);
  const calibration::JpegColourResult undone = calibration::UndoJpegColourRounding(ref_rgb);
  EXPECT_GT(undone.undone_fraction, 0.95);  // measured 0.98: the rest is clipped ink (R, G or B at 0)
  // Where libjpeg's rounding inverts, both give the same colour but for
  // libjpeg's 8-bit Y, Cb, Cr (its integer IDCT's output, rounded: up to
  // half a level each, 1.772 x that in blue through Cb), which the
  // coefficients decoded in floating point do not have: within 1.5 levels,
  // and within 0.6 levels on average (rounding alone: 0.47 for blue); the
  // rest are clipped pixels.
  const cv::Mat diff = cv::abs(LinearToSrgb(undone.linear) - LinearToSrgb(ref_ycc)) * 255.0;
  int close = 0;
  for (int y = 0; y < diff.rows; ++y)
    for (int x = 0; x < diff.cols; ++x) close += cv::norm(diff.at<cv::Vec3f>(y, x), cv::NORM_INF) <= 1.5;
  const cv::Scalar mean_diff = cv::mean(diff);
  std::printf(
      "float coefficients vs libjpeg's 8-bit YCbCr: %.4f within 1.5 levels, mean |diff| %.3f %.3f %.3f\n",
      close / double(diff.total()), mean_diff[0], mean_diff[1], mean_diff[2]);
  EXPECT_GT(close, 0.95 * diff.total());
  for (int c = 0; c < 3; ++c) EXPECT_LT(mean_diff[c], 0.6) << c;
  EXPECT_EQ(ref_file.quantisation.luma_dc, 5);  // libjpeg's quality 85: 16 x 0.3, rounded
  EXPECT_EQ(ref_file.quantisation.chroma_dc, 5);
  EXPECT_EQ(ref_file.quantisation.chroma_subsampling_h, 2);  // OpenCV's default 4:2:0
  EXPECT_EQ(ref_file.quantisation.chroma_subsampling_v, 2);
  CalibrationOptions o;
  o.layout = nuisance::FrameLayout(chart.layout, k.camera);
  o.undo_jpeg_colour = false;  // the chroma as coded: nothing to undo
  o.jpeg_quantisation = {ref_file.quantisation, cap_file.quantisation};
  const LensCalibration a = CalibrateCapture(ref_ycc, cap_ycc, *k.capture.lens, o);
  o.undo_jpeg_colour = true, o.jpeg_quantisation = {};  // RGB decoders: their tables unknown
  const LensCalibration b = CalibrateCapture(ref_rgb, cap_rgb, *k.capture.lens, o);
  const LensCalibration c =
      CalibrateCapture(TruncatingDecoder(ref_ycc), TruncatingDecoder(cap_ycc), *k.capture.lens, o);
  std::printf(
      "YCbCr path v %.4f mm, libjpeg RGB undone %.4f mm, truncating decoder %.4f mm (std %.4f); blue gain "
      "%.5f %.5f %.5f\n",
      a.vertex_distance_m.value * 1e3, b.vertex_distance_m.value * 1e3, c.vertex_distance_m.value * 1e3,
      a.vertex_distance_m.std * 1e3, a.gain[2].value, b.gain[2].value, c.gain[2].value);
  // The coefficient path's v equals that of libjpeg's RGB undone to half a
  // standard error (measured 0.21): the dots' colour differs by libjpeg's
  // 8-bit rounding of Y, Cb and Cr only. The gains differ by the RGB
  // decoder's roundings of each shot's white, which the RGB path keeps (its
  // gain uses the images as decoded): within sqrt(6) x the JPEG term. The
  // truncating decoder's rounding cannot be undone, and the RGB path says so.
  EXPECT_LT(std::abs(a.vertex_distance_m.value - b.vertex_distance_m.value), 0.5 * a.vertex_distance_m.std);
  for (int ch = 0; ch < 3; ++ch)
    EXPECT_LE(std::abs(a.gain[ch].value - b.gain[ch].value), std::sqrt(6.0) * a.gain[ch].budget.jpeg);
  EXPECT_FALSE(Warned(a, "do not decode like libjpeg's"));
  EXPECT_TRUE(Warned(c, "do not decode like libjpeg's"));
  ExpectRecovers({a, k.capture, k.camera}, "coefficient path");
  // Bad files: truncated, not a JPEG, missing.
  std::string bytes;
  {
    std::ifstream in(rp, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  for (const std::string& broken : {bytes.substr(0, bytes.size() / 2), std::string("not a jpeg at all")}) {
    std::ofstream(rp, std::ios::binary | std::ios::trunc) << broken;
    try {
      calibration::ReadJpegExactColour(rp);
      ADD_FAILURE() << "a broken JPEG was read";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("not a readable JPEG: "), std::string::npos) << e.what();
      EXPECT_GT(std::string(e.what()).size(), std::string(e.what()).find("JPEG: ") + 10)
          << "libjpeg's reason: " << e.what();
    }
  }
  std::filesystem::remove(rp), std::filesystem::remove(cp);
  EXPECT_THROW(calibration::ReadJpegExactColour(rp), Error);
}

// ---- 9. What the photographs cannot show: tilt, exposure, tone curve, axis, JPEG -----------

TEST(CaptureNuisance, TiltedSphereIsMeasuredAndWarned) {
  // A sphere tilted 10 deg about the horizontal (pantoscopic): Martin's
  // induced cylinder (0.071 D at 2.25 D) makes the meridians' magnifications
  // differ; the fit measures the tilt from them (within 1.5 deg: tan^2 t is
  // measured to about 5 %) and names it. With --tilt given it is within the targets.
  for (const TrialLens& lens : {kSphere, kPlus1}) {
    Case k = Basic(lens, 111);
    k.capture.tilt_deg = 10, k.capture.tilt_axis_deg = 0;
    const Result r = Calibrate(k, {}, "tilt 10 deg, sphere");
    EXPECT_TRUE(r.fit.tilt_suspected);
    EXPECT_TRUE(Warned(r.fit, "the data prefer a lens tilted by"));
    EXPECT_NEAR(r.fit.tilt_deg, 10, 1.5);
    EXPECT_NEAR(std::min(r.fit.tilt_axis_deg, 180 - r.fit.tilt_axis_deg), 0, 3);
    CalibrationOptions o;
    o.tilt = calibration::LensTilt{10, 0};
    const Result g = Calibrate(k, o, "tilt 10 deg given, sphere");
    ExpectRecovers(g, "tilt given, sphere");
    EXPECT_FALSE(Warned(g.fit, "the data prefer a lens tilted by"));
  }
  // Square to the camera: no tilt warning, the tilt term small (a tilt of
  // the data's standard error).
  const Result clean = Calibrate(Basic(kSphere, 112), {}, "no tilt, sphere");
  EXPECT_FALSE(clean.fit.tilt_suspected);
  EXPECT_FALSE(Warned(clean.fit, "the data prefer a lens tilted by"));
  EXPECT_LT(clean.fit.tilt_deg, 3);
  ExpectRecovers(clean, "no tilt");
}

TEST(CaptureNuisance, TiltedCylinderIsInTheBudgetOrGiven) {
  // A cylinder tilted 10 deg: its meridians and the free camera scale leave
  // nothing that shows a tilt, so v carries the stated tolerance (3 deg) as
  // a half-width beside its standard error and the note names tilt and what
  // twice that costs; given (--tilt 10,0), the fit is within the targets.
  Case k = Basic(kCylinder, 113);
  k.capture.tilt_deg = 10, k.capture.tilt_axis_deg = 0;
  const Result r = Calibrate(k, {}, "tilt 10 deg, cylinder");
  EXPECT_TRUE(Warned(r.fit, "a tilt of the lens cannot be told from a cylinder's vertex distance"));
  EXPECT_GT(r.fit.tilt_halfwidth[0], 0);
  EXPECT_EQ(r.fit.vertex_distance_m.budget.tilt, 0);
  EXPECT_LT(std::abs(r.fit.vertex_distance_m.value - 0.054), kVertexTolM);
  CalibrationOptions o;
  o.tilt = calibration::LensTilt{10, 0};
  const Result g = Calibrate(k, o, "tilt 10 deg given, cylinder");
  ExpectRecovers(g, "tilt given, cylinder");
  EXPECT_FALSE(Warned(g.fit, "cannot be told from a cylinder's"));
  EXPECT_LT(g.fit.vertex_distance_m.budget.tilt,
            0.2e-3);  // the given tilt's 1 deg tolerance (0.13 mm at 10 deg)
}

TEST(CaptureNuisance, ExposureChangeIsRefusedWarnedOrCorrected) {
  // The capture exposed 1.1x: every gain 10 % high, green 1.01 > 1:
  // refused as physically impossible, the exposure named.
  Case up = Basic(kSphere, 121);
  up.capture.exposure = 1.1;
  try {
    Calibrate(up, {}, "capture exposed 1.1x");
    ADD_FAILURE() << "a gain above 1 was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("exposed more than the reference"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("--exposure-ratio"), std::string::npos) << e.what();
  }
  // The same with the ratio known, from metadata (1/110 s against 1/100 s
  // at f/5 and ISO 100) or given: divided out, within the targets.
  CalibrationOptions meta;
  meta.exposure = {calibration::ExposureSettings{1 / 110.0, 5, 100},
                   calibration::ExposureSettings{0.01, 5, 100}};
  const Result m = Calibrate(up, meta, "capture 1.1x, metadata");
  ExpectRecovers(m, "exposure from metadata");
  EXPECT_EQ(m.fit.exposure_source, "metadata");
  EXPECT_NEAR(m.fit.exposure_ratio, 1.1, 1e-12);
  CalibrationOptions given;
  given.exposure_ratio = 1.1;
  ExpectRecovers(Calibrate(up, given, "capture 1.1x, ratio given"), "exposure ratio given");
  // The reference exposed 1.1x (the capture 1 / 1.1 of it): gains 9 % low,
  // below any clear lens's transmission, warned of; with metadata, corrected.
  Case down = Basic(kCylinder, 122);
  down.capture.exposure = 1 / 1.1;
  const Result d = Calibrate(down, {}, "reference exposed 1.1x");
  EXPECT_TRUE(Warned(d.fit, "below what a clear lens transmits"));
  CalibrationOptions meta2;
  meta2.exposure = {calibration::ExposureSettings{0.011, 5, 100},
                    calibration::ExposureSettings{0.01, 5, 100}};
  const Result dm = Calibrate(down, meta2, "reference 1.1x, metadata");
  ExpectRecovers(dm, "reference exposure from metadata");
  EXPECT_FALSE(Warned(dm.fit, "below what a clear lens transmits"));
  // Equal exposures: no exposure warning.
  EXPECT_FALSE(Warned(Calibrate(Basic(kCylinder, 123), {}, "equal exposures").fit, "clear lens transmits"));
}

TEST(CaptureNuisance, ToneCurveWithoutAStepWedgeIsWarnedWithItsSize) {
  // A power-law camera curve (code = l^(1 / 2.8)) and no wedge in the
  // layout: the gains are off by 1.2-1.3 %; the warning states the size the
  // curve can cause and the standard errors carry it (3 SE).
  Case k = Basic(kCylinder, 131);
  k.camera.tone_gamma = 2.8;
  CalibrationOptions o;
  o.layout = nuisance::FrameLayout(HiChart(k.camera).layout, k.camera);
  o.layout->grey_steps.clear();
  const Result r = Calibrate(k, o, "tone 2.8, no wedge");
  EXPECT_TRUE(Warned(r.fit, "no step wedge in the layout"));
  ExpectRecovers(r, "tone curve without wedge", /*linear_data=*/false);
  for (int ch = 0; ch < 3; ++ch) EXPECT_GT(r.fit.gain[ch].budget.tone_curve, 0.01 * r.fit.gain[ch].value);
  // Linear input: nothing to assume, no warning, no term.
  Case lin = Basic(kCylinder, 132);
  lin.camera.linear_output = true;
  CalibrationOptions ol = o;
  ol.linear_input = true;
  const Result l = Calibrate(lin, ol, "linear, no wedge");
  EXPECT_FALSE(Warned(l.fit, "no step wedge"));
  EXPECT_EQ(l.fit.gain[1].budget.tone_curve, 0);
  ExpectRecovers(l, "linear input without wedge");
}

TEST(CaptureNuisance, NominalAxisOffIsWarned) {
  // The lens's axis 20 deg from the nominal one (69 against 89): the fitted
  // axis offset follows the photographs and the warning names the axis.
  Case k = Basic(kCylinder, 141);
  TrialLens truth = kCylinder;
  truth.axis_deg = 89;
  k.capture.lens = truth;
  CalibrationOptions o;
  o.layout = nuisance::FrameLayout(HiChart(k.camera).layout, k.camera);
  Shot ref;
  ref.seed = k.reference_seed;
  const cv::Mat reference = nuisance::Photograph(HiChart(k.camera), k.camera, ref);
  const cv::Mat capture = nuisance::Photograph(HiChart(k.camera), k.camera, k.capture);
  o.jpeg_systematics = false;
  const LensCalibration f = CalibrateCapture(reference, capture, kCylinder, o);
  PrintFit(f, k, "axis 20 deg off");
  EXPECT_TRUE(f.axis_offset_suspected);
  EXPECT_TRUE(Warned(f, "the fitted cylinder axis is"));
  EXPECT_NEAR(f.axis_offset_deg.value, 20, 1);
  // The right axis: no warning.
  EXPECT_FALSE(Warned(Calibrate(Basic(kCylinder, 142), {}, "axis right").fit, "the fitted cylinder axis is"));
}

TEST(CaptureNuisance, JpegQuality75WithSubsampledChromaIsWarnedOrWithinTargets) {
  // libjpeg's quality 75 with 4:2:0 chroma (OpenCV's default): the gains'
  // JPEG term from the tables grows past 0.2 % and is warned of, naming the
  // quality and the subsampling; the error stays within 3 SE.
  for (const TrialLens& lens : {kSphere, kCylinder}) {
    Case k = Basic(lens, 151);
    k.camera.jpeg_quality = 75;
    const Result r = Calibrate(k, {}, "JPEG q75 4:2:0");
    ExpectRecovers(r, "JPEG q75", /*linear_data=*/false);
    bool within = true;
    for (int ch = 0; ch < 3; ++ch)
      within = within && std::abs(r.fit.gain[ch].value / k.capture.transmission[ch] - 1) < kGainTolRel;
    EXPECT_TRUE(within || Warned(r.fit, "JPEG quantisation leaves the gains uncertain"));
    EXPECT_TRUE(Warned(r.fit, "subsampled 2x2"));
  }
}

// ---- 10. Linear input: a float TIFF pair with its metadata ---------------------------------

// `linear` (RGB) as a 32-bit float TIFF carrying an exposure in its EXIF.
void WriteLinearTiff(const std::string& path, const cv::Mat& linear, const calibration::ExposureSettings& e) {
  OIIO::ImageSpec spec(linear.cols, linear.rows, 3, OIIO::TypeDesc::FLOAT);
  spec.attribute("ExposureTime", static_cast<float>(e.time_s));
  spec.attribute("FNumber", static_cast<float>(e.f_number));
  spec.attribute("Exif:PhotographicSensitivity", static_cast<int>(e.iso));
  auto out = OIIO::ImageOutput::create(path);
  ASSERT_TRUE(out && out->open(path, spec)) << OIIO::geterror();
  const cv::Mat c = linear.isContinuous() ? linear : linear.clone();
  ASSERT_TRUE(out->write_image(OIIO::TypeDesc::FLOAT, c.ptr<float>()));
  out->close();
}

TEST(CaptureNuisance, LinearTiffPairCalibratesAsTheSimulatedLinearData) {
  // The camera's linear values (RAW developed linear, before any tone
  // curve), the capture exposed 1.1x (1/100 s against 1/110 s), written as
  // float TIFFs with their exposures in EXIF, read back as `lgtsim
  // calibrate` reads them (ReadColor: floats as linear; the metadata through
  // OpenImageIO): the same fit as the data in memory with the ratio given,
  // to the last bit (float TIFF is lossless), and within the targets.
  Case k = Basic(kCylinder, 161);
  k.camera.linear_output = true;
  k.capture.exposure = 1.1;
  Shot ref;
  ref.seed = 5;
  const lgtsim::Chart& chart = HiChart(k.camera);
  const cv::Mat reference = nuisance::Photograph(chart, k.camera, ref);
  const cv::Mat capture = nuisance::Photograph(chart, k.camera, k.capture);
  const auto dir = std::filesystem::temp_directory_path();
  const std::string rp = (dir / "lgtsim_linear_ref.tif").string(),
                    cp = (dir / "lgtsim_linear_cap.tif").string();
  WriteLinearTiff(rp, reference, {1 / 110.0, 5.6, 100});
  WriteLinearTiff(cp, capture, {1 / 100.0, 5.6, 100});
  CalibrationOptions o;
  o.layout = nuisance::FrameLayout(chart.layout, k.camera);
  o.jpeg_systematics = false, o.linear_input = true;
  CalibrationOptions from_files = o;
  from_files.exposure = {calibration::ReadExposureSettings(rp), calibration::ReadExposureSettings(cp)};
  ASSERT_TRUE(from_files.exposure[0] && from_files.exposure[1]);
  EXPECT_NEAR(from_files.exposure[0]->time_s, 1 / 110.0, 1e-7);
  EXPECT_NEAR(from_files.exposure[1]->f_number, 5.6, 1e-6);
  // OpenImageIO's TIFF writer drops the ISO (its JPEG writer keeps it): taken as equal where neither states
  // it.
  EXPECT_EQ(from_files.exposure[0]->iso, from_files.exposure[1]->iso);
  const LensCalibration file = CalibrateCapture(ReadColor(rp), ReadColor(cp), kCylinder, from_files);
  std::filesystem::remove(rp), std::filesystem::remove(cp);
  o.exposure_ratio = 1.1;
  const LensCalibration memory = CalibrateCapture(reference, capture, kCylinder, o);
  PrintFit(file, k, "linear TIFF pair");
  EXPECT_EQ(file.exposure_source, "metadata");
  // The metadata's float exposure times: the ratio to 1e-6.
  EXPECT_NEAR(file.exposure_ratio, 1.1, 1e-6);
  EXPECT_NEAR(file.vertex_distance_m.value, memory.vertex_distance_m.value, 1e-12);
  for (int ch = 0; ch < 3; ++ch)
    EXPECT_NEAR(file.gain[ch].value, memory.gain[ch].value, 1e-6 * memory.gain[ch].value);
  ExpectRecovers({file, k.capture, k.camera}, "linear TIFF pair");
  EXPECT_FALSE(Warned(file, "tone curve"));
  // No metadata in a file: none read.
  const std::string bare = (dir / "lgtsim_linear_bare.tif").string();
  {
    OIIO::ImageSpec spec(8, 8, 3, OIIO::TypeDesc::FLOAT);
    auto out = OIIO::ImageOutput::create(bare);
    ASSERT_TRUE(out && out->open(bare, spec));
    std::vector<float> px(8 * 8 * 3, 0.5f);
    out->write_image(OIIO::TypeDesc::FLOAT, px.data());
    out->close();
  }
  EXPECT_FALSE(calibration::ReadExposureSettings(bare).has_value());
  std::filesystem::remove(bare);
  try {  // a file that cannot be read is an input error (exit status 3), not a usage error
    calibration::ReadExposureSettings(bare);
    ADD_FAILURE() << "no error for a missing file";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kInput) << e.what();
  }
}

}  // namespace
}  // namespace lgtsim
