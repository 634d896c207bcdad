// CalibrateCapture (lens_calibration.h): the steps in order, in the manner of
// Ceres' examples/bundle_adjuster.cc; the data are measurements.h's, the
// problems and budget fit_steps.h's, the JSON calibration_json.cpp's.
#include "calibration/lens_calibration.h"

#include <ceres/jet.h>

#include <cmath>
#include <limits>
#include <string>

#include "calibration/fit_steps.h"
#include "calibration/measurements.h"
#include "calibration/residuals.h"
#include "core/error.h"

namespace lgtsim::calibration {

namespace {

using detail::Fmt;
using detail::kDeg;

void RequireInputs(const cv::Mat& reference, const cv::Mat& capture, const TrialLens& lens) {
  Require(!reference.empty() && reference.type() == CV_32FC3,
          "calibration: the reference must be a linear RGB float image");
  Require(!capture.empty() && capture.type() == CV_32FC3,
          "calibration: the capture must be a linear RGB float image");
  Require(reference.size() == capture.size(),
          "calibration: the reference is " + std::to_string(reference.cols) + "x" +
              std::to_string(reference.rows) + " but the capture is " + std::to_string(capture.cols) + "x" +
              std::to_string(capture.rows) + "; both must come from the same camera");
  Require(std::isfinite(lens.sphere_D) && std::isfinite(lens.cylinder_D) && lens.axis_deg >= 0 &&
              lens.axis_deg <= 180,
          "calibration: the trial lens needs finite powers and an axis in [0, 180] degrees");
}

// The chart's distance for the magnification: the option, else the layout's,
// else infinity (eq. 5) with a warning of the bias that leaves in v.
double ChartDistance(const CalibrationOptions& opt, const TrialLens& lens, LensCalibration& out) {
  const std::optional<double> d = opt.chart_distance_m ? opt.chart_distance_m
                                                       : (opt.layout && opt.layout->distance_m > 0
                                                              ? std::optional<double>(opt.layout->distance_m)
                                                              : std::nullopt);
  if (!d) {
    out.warnings.push_back(
        "the chart's distance is not known (no layout, no --distance): the distant-object "
        "magnification 1 / (1 - v P) is used, and v comes out short by about v^2 / d (0.4 mm at "
        "7 m for 54 mm)");
    return std::numeric_limits<double>::infinity();
  }
  Require(std::isfinite(*d) && *d > std::max(lens.vertex_m, 0.1),
          "calibration: the chart's distance must be finite and beyond the lens (> 0.1 m), got " + Fmt(*d) +
              " m");
  return *d;
}

// Step 5: the corrections table2 applies, from the fit.
Corrections FittedCorrections(const LensCalibration& c) {
  // Effective powers S M (appendix A) with the fitted green magnification,
  // chromatic ones S M (mu_c - 1) / (mu_y - 1) with the fitted indices when
  // the lateral colour was resolved, else the paper's (not observable here).
  const bool fitted_index = c.vertex_distance_m.observable && c.dispersion_resolved;
  const std::array<double, 2> power = {c.lens.PowerAlongAxis(), c.lens.PowerAcrossAxis()};
  std::array<double, 3> pa{}, pp{};
  // The effective power's M is eq. 5's at the fitted v (the defocus of a lens
  // at v, whatever the chart's distance and the camera's scale did to the
  // observed magnification); green's observed M where v is not observable.
  std::array<double, 2> m{};
  for (int k = 0; k < 2; ++k)
    m[k] = c.vertex_distance_m.observable ? SpectacleMagnification(power[k], c.vertex_distance_m.value)
                                          : c.magnification[1][k].value;
  for (int ch = 0; ch < 3; ++ch) {
    const double mu = fitted_index ? c.refractive_index[ch].value : kLensIndex[ch];
    pa[ch] = ChromaticPower(power[0] * m[0], mu);
    pp[ch] = ChromaticPower(power[1] * m[1], mu);
  }
  Corrections corr;
  corr.source = std::string("calibration (lgtsim calibrate): fitted geometry and gain") +
                (c.gain[0].observable ? "" : " (gain not observable: 1)") +
                (fitted_index ? ", fitted refractive indices and lateral colour"
                              : ", the paper's refractive indices (dispersion not resolved)");
  corr.geometry = c.Geometry(1);
  for (int ch = 0; ch < 3; ++ch) corr.gain[ch] = c.gain[ch].observable ? c.gain[ch].value : 1.0;
  corr.axis_deg = std::fmod(c.lens.axis_deg + c.axis_offset_deg.value, 180.0);
  if (corr.axis_deg < 0) corr.axis_deg += 180;
  corr.power_axis_D = pa;
  corr.power_across_D = pp;
  corr.nominal_axis_D = power[0] * m[0];
  corr.nominal_across_D = power[1] * m[1];
  // Each channel's own fitted map (lateral colour), when the dispersion was resolved.
  corr.lateral_colour = fitted_index;
  corr.channel_geometry = {corr.geometry, corr.geometry, corr.geometry};
  if (fitted_index) corr.channel_geometry = {c.Geometry(0), corr.geometry, c.Geometry(2)};
  return corr;
}

}  // namespace

LensCalibration CalibrateCapture(const cv::Mat& reference_in, const cv::Mat& capture_in,
                                 const TrialLens& nominal_lens, const CalibrationOptions& opt) {
  using namespace detail;  // the steps (measurements.h, fit_steps.h)
  RequireInputs(reference_in, capture_in, nominal_lens);
  const TrialLens lens = FittedLens(nominal_lens, opt);  // tilted when given
  LensCalibration out;
  out.lens = lens, out.nominal_lens = nominal_lens;
  Images im = PrepareImages(reference_in, capture_in, opt, out);  // 0. JPEG colour rounding undone
  out.center_px =
      opt.center_px.value_or(cv::Point2d((im.capture.cols - 1) / 2.0, (im.capture.rows - 1) / 2.0));
  Require(InsideWithMargin(out.center_px, im.capture.size(), 0),
          "calibration: the optical centre must lie in the image");
  const cv::Point2d c = out.center_px;
  out.fit_axis_deg = lens.axis_deg;
  const double axis_rad = lens.axis_deg * kDeg;
  const std::array<double, 2> power = {lens.PowerAlongAxis(), lens.PowerAcrossAxis()};
  out.chart_distance_m = ChartDistance(opt, lens, out);
  for (int i = 0; i < 2; ++i)
    if (opt.jpeg_quantisation[i])
      out.jpeg_dc_steps[i] = {opt.jpeg_quantisation[i]->luma_dc, opt.jpeg_quantisation[i]->chroma_dc};

  // 1. Fiducials: in the reference, matched in the capture from the nominal
  //    lens's map, then centroided per channel.
  const ReferenceDots dots = FindReferenceDots(im.ref_gray, opt);
  out.fiducials_reference = static_cast<int>(dots.pts.size());
  const DotWindows windows = WindowsFor(dots);
  FitToneCurve(im, dots, opt, out);             // 0c. the camera's tone curve from the step wedge
  const Images unflattened = im;                // shares the pixels: FlattenFalloff makes new ones
  FlattenFalloff(im, dots, windows, opt, out);  // 0b. vignetting
  const cv::Matx23d nominal = MagnificationMap(
      SpectacleMagnification(power[0], lens.vertex_m, out.chart_distance_m),
      SpectacleMagnification(power[1], lens.vertex_m, out.chart_distance_m), lens.axis_deg, c);
  const Matches matches = MatchInCapture(im, dots, windows, nominal, opt);
  const Blur blur = EstimateBlur(im, dots, windows, matches);
  out.blur_px = blur.capture_px;
  const double focal_px = FocalLength(opt, dots);
  CheckBlur(blur, lens, focal_px, opt, out);
  std::vector<DotPair> pairs = ChannelCentroids(im, dots, matches, blur, opt.min_matched, out);

  const MagnificationFit fit = FitMagnification(pairs, matches.affine, c, axis_rad, power,
                                                im.reference.size(), focal_px, opt, out);  // 2.
  CheckAxis(opt, out);
  VertexStep(opt, out);                                          // 3.
  FitGain(im, dots, windows, blur, fit, c, axis_rad, opt, out);  // 4.
  if (out.falloff_fitted) VignettingTerm(unflattened, dots, windows, matches, blur, focal_px, opt, out);
  ApplyExposure(opt, out);
  CheckGains(opt, out);
  CheckGainColour(opt, out);
  if (!out.converged)
    out.warnings.push_back("a solve did not converge or a covariance failed: treat the values with care");
  out.corrections = FittedCorrections(out);  // 5.
  return out;
}

// The residual's own map (LensMagnificationResidual::Map), affine in the
// point: its value and derivatives at the centre (ceres::Jet) are the 2x3.
cv::Matx23d LensCalibration::Geometry(int channel) const {
  using J = ceres::Jet<double, 2>;
  const LensMagnificationResidual model(0, 0, 0, 0, center_px.x, center_px.y, fit_axis_deg * kDeg);
  const J pose[3] = {J(translation_px[0].value), J(translation_px[1].value), J(rotation_deg.value * kDeg)};
  const J offset(axis_offset_deg.value * kDeg);
  const J m[2] = {J(magnification[channel][0].value), J(magnification[channel][1].value)};
  J p[2];
  model.Map(pose, &offset, m, J(center_px.x, 0), J(center_px.y, 1), p);
  cv::Matx23d g;
  for (int r = 0; r < 2; ++r) {
    g(r, 0) = p[r].v[0];
    g(r, 1) = p[r].v[1];
    g(r, 2) = p[r].a - p[r].v[0] * center_px.x - p[r].v[1] * center_px.y;
  }
  return g;
}

}  // namespace lgtsim::calibration
