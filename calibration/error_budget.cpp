// The calibration's standard errors' systematic terms (lens_calibration.h's
// ErrorBudget; docs/model-choices.md, "The standard errors' budget"): what
// the residuals cannot show and the covariance therefore does not hold.
#include <numbers>

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "calibration/fit_steps.h"
#include "calibration/measurements.h"
#include "core/error.h"
#include "core/image.h"
#include "core/statistics.h"

namespace lgtsim::calibration {

double ErrorBudget::Total() const {
  return std::sqrt(statistical * statistical + camera_scale * camera_scale + distortion * distortion +
                   vignetting * vignetting + quantisation * quantisation + jpeg * jpeg +
                   tone_curve * tone_curve + exposure * exposure + tilt * tilt);
}

namespace detail {

// JPEG's chroma coding (CalibrationOptions::jpeg_chroma_lateral_fraction):
// a fixed floor plus a fraction of the lateral colour, which 4:2:0
// subsampling and chroma quantisation partly erase or distort. The shift is
// much the same for the dots of a ring (radial, the lateral colour's own
// pattern), so the residuals do not show it; it averages down only over
// dots at different block phases, hence / sqrt(dots). The lateral colour is
// the larger of the fitted one and the one the paper's dispersion predicts
// at the green-fitted vertex distance, over both meridians (the codec mixes
// them: a plano meridian's red/blue magnification moves too).
// Every channel, green included, also gets jpeg_magnification_sigma: the
// 8 x 8 luma quantisation moves a heavily blurred, low-contrast dot by a
// few hundredths of a pixel, much alike over the ring.
std::array<std::array<double, 2>, 3> JpegMagnificationFloor(const MagnificationFit& fit,
                                                            const std::array<double, 2>& power, size_t dots,
                                                            double distance_m,
                                                            const CalibrationOptions& opt) {
  std::array<std::array<double, 2>, 3> floor{};
  if (!opt.jpeg_systematics) return floor;
  floor[1] = {opt.jpeg_magnification_sigma, opt.jpeg_magnification_sigma};
  for (int ch : {0, 2}) {
    double lateral = 0;
    for (int k = 0; k < 2; ++k) {
      const double m_g = fit.m[1][k];
      lateral = std::max(lateral, std::abs(fit.m[ch][k] - m_g));
      if (std::abs(power[k]) >= opt.min_power_D && std::isfinite(m_g) && m_g > 0) {
        const double v = VertexFromMagnification(m_g, power[k], distance_m);  // green at mu_y, solved for v
        const double p_c = ChromaticPower(power[k], kLensIndex[ch]);
        if (std::isfinite(v))
          lateral = std::max(lateral, std::abs(SpectacleMagnification(p_c, v, distance_m) - m_g));
      }
    }
    const double fraction = opt.jpeg_chroma_lateral_fraction / std::sqrt(static_cast<double>(dots));
    for (int k = 0; k < 2; ++k) floor[ch][k] = std::hypot(opt.jpeg_magnification_sigma, fraction * lateral);
  }
  return floor;
}

// With a camera model: its k1 known within camera_k1_tolerance. A dot at r
// from the principal point, magnified to M r, moves by dk1 (M^2 - 1) r^3 / f^2
// more than the reference's, so the fitted M moves by M dk1 |M^2 - 1| <r^2> / f^2
// (<r^2> over the reference's dots).
double CameraModelDistortionTerm(double m, const std::vector<DotPair>& pairs, const CameraOptics& cam,
                                 double tol) {
  const double f = cam.camera_matrix(0, 0), px = cam.camera_matrix(0, 2), py = cam.camera_matrix(1, 2);
  double r2 = 0;
  for (const DotPair& p : pairs) r2 += std::pow(p.ref[1].x - px, 2) + std::pow(p.ref[1].y - py, 2);
  r2 /= std::max<size_t>(1, pairs.size());
  return m * tol * std::abs(m * m - 1) * r2 / (f * f);
}

// ErrorBudget::tone_curve of a gain: the curve's (g1, g2) covariance carried
// to log(gain) = log u(d_cap) - log u(d_ref), Jacobian (L_c - L_r, L_c^2 - L_r^2)
// at the white levels d (as decoded, before the curve), and in quadrature
// the series' truncation: the change of log(gain) when the curve takes an
// L^3 term as well.
double ToneCurveTerm(const ToneCurve& t, double gain, double ref_white_linear) {
  if (!t.fitted) return 0;
  // The levels as decoded: u^-1 of the linear ones, by bisection in log d.
  auto decoded_log = [&](double linear) {
    double a = t.lo - 5, b = t.hi + 5;
    for (int i = 0; i < 60; ++i) {
      const double m = 0.5 * (a + b);
      (t.LogU(m) < std::log(linear) ? a : b) = m;
    }
    return 0.5 * (a + b);
  };
  const double lr = decoded_log(ref_white_linear), lc = decoded_log(gain * ref_white_linear);
  const cv::Vec2d j(lc - lr, lc * lc - lr * lr);
  const double cubic = t.cubic[0] * j[0] + t.cubic[1] * j[1] + t.cubic[2] * (lc * lc * lc - lr * lr * lr);
  const double truncation = std::abs(cubic - (t.g1 * j[0] + t.g2 * j[1]));
  return gain * std::hypot(std::sqrt(std::max(0.0, j.dot(t.cov * j))), truncation);
}

// Half an 8-bit sRGB level at linear level l, relative to l.
double HalfLevelRelative(double l) {
  const double l0 = std::max(l, 0.0031308);
  const double ds_dl = 1.055 / 2.4 * std::pow(l0, 1 / 2.4 - 1);  // sRGB slope
  return 0.5 / 255 / ds_dl / l0;
}

// ErrorBudget::quantisation of one image's white, relative, per channel: an
// 8-bit level at the white level l times the rms error of a quantised mean
// under Gaussian noise of sigma levels, exp(-2 pi^2 sigma^2) / sqrt(12) (the
// uniform rounding error without noise; with noise, the damping of the
// first harmonic of the rounding's sawtooth: Widrow & Kollar, "Quantization
// Noise", 2008, ch. 4). sigma: the median over the white cells of the
// standard deviation of horizontal neighbours' differences / sqrt(2). 0 where
// the image is not 8-bit data (under 95 % of the cells' levels within 0.02
// of a code).
std::array<double, 3> QuantisationRelative(const cv::Mat& linear, const std::vector<cv::Rect>& rects) {
  std::array<std::vector<double>, 3> sigma, level;
  size_t on_code = 0, total = 0;
  for (const cv::Rect& r0 : rects) {
    const cv::Rect r = r0 & cv::Rect(0, 0, linear.cols, linear.rows);
    if (r.width < 2 || r.height < 1) continue;
    const cv::Mat code = LinearToSrgb(cv::Mat(linear(r))) * 255.0;
    for (int ch = 0; ch < 3; ++ch) {
      double s1 = 0, s2 = 0, sum = 0;
      int n = 0;
      for (int y = 0; y < code.rows; ++y)
        for (int x = 0; x < code.cols; ++x) {
          const float v = code.at<cv::Vec3f>(y, x)[ch];
          sum += v, ++total, on_code += std::abs(v - std::round(v)) <= 0.02f;
          if (x == 0) continue;
          const double d = v - code.at<cv::Vec3f>(y, x - 1)[ch];
          s1 += d, s2 += d * d, ++n;
        }
      sigma[ch].push_back(std::sqrt(std::max(0.0, s2 / n - (s1 / n) * (s1 / n)) / 2));
      level[ch].push_back(SrgbToLinear(static_cast<float>(sum / r.area() / 255.0)));
    }
  }
  std::array<double, 3> q{};
  if (total == 0 || on_code < 0.95 * total) return q;
  constexpr double kPi = std::numbers::pi;
  for (int ch = 0; ch < 3; ++ch) {
    const double sd = Median(sigma[ch]);
    q[ch] = 2 * HalfLevelRelative(Median(level[ch])) * std::exp(-2 * kPi * kPi * sd * sd) / std::sqrt(12.0);
  }
  return q;
}

// ErrorBudget::jpeg of one image's white, relative, per channel, from its
// file's quantisation tables: FlatAreaLevelError (the DC steps' uniform
// error of a flat area's Y, Cb and Cr, in 8-bit levels of R, G, B) at the
// white cells' median level d as decoded, relative in linear light through
// the sRGB slope there and the tone curve's d log u / d log d.
std::array<double, 3> JpegWhiteRelative(const cv::Mat& linear, const std::vector<cv::Rect>& rects,
                                        const JpegQuantisation& quantisation, const ToneCurve& tone) {
  const std::array<double, 3> level_error = FlatAreaLevelError(quantisation);
  std::array<std::vector<double>, 3> level;
  for (const cv::Rect& r0 : rects) {
    const cv::Rect r = r0 & cv::Rect(0, 0, linear.cols, linear.rows);
    if (r.area() == 0) continue;
    const cv::Scalar m = cv::mean(linear(r));
    for (int ch = 0; ch < 3; ++ch) level[ch].push_back(m[ch]);
  }
  std::array<double, 3> rel{};
  for (int ch = 0; ch < 3 && !level[ch].empty(); ++ch) {
    const double d = std::max(Median(level[ch]), 1e-4);
    rel[ch] = level_error[ch] * 2 * HalfLevelRelative(d) * tone.Slope(std::log(d));
  }
  return rel;
}

// ErrorBudget::vignetting: steps 1d-4 again on the photographs flattened by
// the falloff field short of its highest term (r^6); each estimate's change
// is its vignetting term (the truncation of the field's series is bounded by
// its last term). The v and gains' changes are taken directly, not through
// the magnifications: they are common to every channel.
void VignettingTerm(const Images& raw, const ReferenceDots& dots, const DotWindows& w, const Matches& m,
                    const Blur& b, double focal_px, const CalibrationOptions& opt, LensCalibration& out) {
  Images alt = raw;
  LensCalibration a;
  a.lens = out.lens, a.center_px = out.center_px, a.chart_distance_m = out.chart_distance_m;
  FlattenFalloff(alt, dots, w, opt, a, kFieldTerms - 1);
  if (!a.falloff_fitted) return;
  const double axis_rad = out.lens.axis_deg * kDeg;
  const std::array<double, 2> power = {out.lens.PowerAlongAxis(), out.lens.PowerAcrossAxis()};
  try {
    std::vector<DotPair> pairs = ChannelCentroids(alt, dots, m, b, opt.min_matched, a);
    const MagnificationFit fit = FitMagnification(pairs, m.affine, out.center_px, axis_rad, power,
                                                  raw.reference.size(), focal_px, opt, a);
    if (out.vertex_distance_m.observable) FitVertexAndDispersion(out.lens, opt, a);
    if (out.gain[0].observable) FitGain(alt, dots, w, b, fit, out.center_px, axis_rad, opt, a);
  } catch (const Error& e) {
    out.warnings.push_back(
        std::string("the vignetting term of the standard errors could not be evaluated: ") + e.what());
    return;
  }
  auto add = [](Estimate& e, const Estimate& alt_e) {
    if (!e.observable || !alt_e.observable || !std::isfinite(alt_e.value)) return;
    e.budget.vignetting = std::abs(alt_e.value - e.value);
    e.std = e.budget.Total();
  };
  for (int ch = 0; ch < 3; ++ch)
    for (int k = 0; k < 2; ++k) add(out.magnification[ch][k], a.magnification[ch][k]);
  if (out.vertex_distance_m.observable) {
    add(out.vertex_distance_m, a.vertex_distance_m);
    add(out.refractive_index[0], a.refractive_index[0]);
    add(out.refractive_index[2], a.refractive_index[2]);
  }
  if (out.gain[0].observable && a.gain[0].observable)
    for (int ch = 0; ch < 3; ++ch) add(out.gain[ch], a.gain[ch]);
}

}  // namespace detail

}  // namespace lgtsim::calibration
