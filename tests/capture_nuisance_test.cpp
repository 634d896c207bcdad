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
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <string>

#include "calibration/lens_calibration.h"
#include "core/error.h"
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
  Require(cam.frame == Camera{}.frame && cam.focal_px == Camera{}.focal_px && cam.distance_m == Camera{}.distance_m,
          "the test's chart is drawn for the default frame");
  return chart;
}

Result Calibrate(const Case& k, CalibrationOptions o = {}, const std::string& name = "") {
  Shot ref;
  ref.seed = k.reference_seed;
  const lgtsim::Chart& chart = HiChart(k.camera);
  const cv::Mat reference = nuisance::Photograph(chart, k.camera, ref);
  const cv::Mat capture = nuisance::Photograph(chart, k.camera, k.capture);
  if (!o.layout) o.layout = nuisance::FrameLayout(chart.layout, k.camera);
  o.jpeg_systematics = k.camera.jpeg_quality > 0;
  TrialLens nominal = *k.capture.lens;
  Result r{CalibrateCapture(reference, capture, nominal, o), k.capture, k.camera};
  const LensCalibration& f = r.fit;
  std::printf("%-26s v %.3f mm (err %+.3f, std %.3f)  gain err %+.3f%% %+.3f%% %+.3f%%  n %d  rms %.3f  "
              "scale %.5f +- %.5f  warnings %zu\n",
              name.c_str(), f.vertex_distance_m.value * 1e3, (f.vertex_distance_m.value - nominal.vertex_m) * 1e3,
              f.vertex_distance_m.std * 1e3, 100 * (f.gain[0].value / k.capture.transmission[0] - 1),
              100 * (f.gain[1].value / k.capture.transmission[1] - 1),
              100 * (f.gain[2].value / k.capture.transmission[2] - 1), f.fiducials_matched, f.rms_residual_px,
              f.camera_scale.value, f.camera_scale.std, f.warnings.size());
  for (const std::string& w : f.warnings) std::printf("    warning: %s\n", w.c_str());
  return r;
}

void ExpectRecovers(const Result& r, const std::string& what) {
  SCOPED_TRACE(what);
  const LensCalibration& f = r.fit;
  const TrialLens& lens = *r.truth.lens;
  EXPECT_TRUE(f.converged);
  ASSERT_TRUE(f.vertex_distance_m.observable);
  const double err = f.vertex_distance_m.value - lens.vertex_m;
  EXPECT_LT(std::abs(err), kVertexTolM);
  EXPECT_LT(std::abs(err), kSigmas * f.vertex_distance_m.std) << "std " << f.vertex_distance_m.std;
  for (int ch = 0; ch < 3; ++ch) {
    const double g = r.truth.transmission[ch];
    EXPECT_LT(std::abs(f.gain[ch].value - g), kGainTolRel * g) << "channel " << ch;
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
  for (const std::string& w : r.fit.warnings) warned = warned || w.find("distance is not known") != std::string::npos;
  EXPECT_TRUE(warned);
}

}  // namespace
}  // namespace lgtsim
