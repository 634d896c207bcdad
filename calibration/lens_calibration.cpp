#include "calibration/lens_calibration.h"
#include "calibration/jpeg_colour.h"

#include <ceres/ceres.h>
#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <numbers>
#include <sstream>

#include "calibration/fit_steps.h"
#include "calibration/residuals.h"
#include "core/error.h"
#include "core/image.h"
#include "core/statistics.h"

namespace lgtsim::calibration {

namespace {

using detail::BlockStd;
using detail::FitVertexAndDispersion;
using detail::Fmt;
using detail::kDeg;
using detail::kNaN;
using detail::SmallProblemOptions;
// RefineCentroid's background ring reaches this far beyond its window.
constexpr double kRingReachPx = 6.0;
// A libjpeg-decoded image inverts for all but ~0.1 % of its pixels (clipped ones).
constexpr double kMinUndoneFraction = 0.9;

// 1.4826 x median absolute deviation: sigma of the Gaussian core of `v`.
double RobustSigma(const std::vector<double>& v) {
  const double m = Median(v);
  std::vector<double> d;
  for (double x : v) d.push_back(std::abs(x - m));
  return 1.4826 * Median(d);
}

cv::Mat Gray(const cv::Mat& rgb) {
  cv::Mat g;
  cv::transform(rgb, g, cv::Matx13f(1.f / 3, 1.f / 3, 1.f / 3));
  return g;
}

bool InsideWithMargin(const cv::Point2d& p, const cv::Size& s, double margin) {
  return p.x >= margin && p.y >= margin && p.x <= s.width - 1 - margin && p.y <= s.height - 1 - margin;
}

// ECC (Evangelidis & Psarakis) affine alignment of reduced, smoothed images,
// started from `init`; returns `init` when ECC fails.
cv::Matx23d EccAlign(const cv::Mat& ref_gray, const cv::Mat& cap_gray, const cv::Matx23d& init) {
  const double s = std::min(1.0, 480.0 / std::max(ref_gray.cols, ref_gray.rows));
  cv::Mat r, c;
  cv::resize(ref_gray, r, {}, s, s, cv::INTER_AREA);
  cv::resize(cap_gray, c, {}, s, s, cv::INTER_AREA);
  // Reduced pixel coordinates: x_s = s x + o, o = (s - 1) / 2.
  const double o = (s - 1) / 2;
  const cv::Matx33d to_small(s, 0, o, 0, s, o, 0, 0, 1), to_full = to_small.inv();
  const cv::Matx33d init3(init(0, 0), init(0, 1), init(0, 2), init(1, 0), init(1, 1), init(1, 2), 0, 0, 1);
  const cv::Matx33d w_small = to_small * init3 * to_full;
  cv::Mat warp = (cv::Mat_<float>(2, 3) << w_small(0, 0), w_small(0, 1), w_small(0, 2), w_small(1, 0),
                  w_small(1, 1), w_small(1, 2));
  try {
    cv::findTransformECC(r, c, warp, cv::MOTION_AFFINE,
                         cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 200, 1e-6),
                         cv::noArray(), 5);
  } catch (const cv::Exception&) {
    return init;
  }
  const cv::Matx33d w3(warp.at<float>(0, 0), warp.at<float>(0, 1), warp.at<float>(0, 2), warp.at<float>(1, 0),
                       warp.at<float>(1, 1), warp.at<float>(1, 2), 0, 0, 1);
  const cv::Matx33d full = to_full * w3 * to_small;
  return {full(0, 0), full(0, 1), full(0, 2), full(1, 0), full(1, 1), full(1, 2)};
}

struct Found {
  int ref = -1;  // index into the reference fiducials
  Centroid cap;
};

// Looks for every reference fiducial near its place under `w` in the capture.
std::vector<Found> FindInCapture(const cv::Mat& cap_gray, const std::vector<cv::Point2d>& ref_pts,
                                 const cv::Matx23d& w, double window, double search, int* expected,
                                 int* occluded = nullptr) {
  std::vector<Found> out;
  int n_expected = 0;
  if (occluded) *occluded = 0;
  for (size_t i = 0; i < ref_pts.size(); ++i) {
    const cv::Point2d p = Apply(w, ref_pts[i]);
    if (!InsideWithMargin(p, cap_gray.size(), window + kRingReachPx + 1)) continue;
    ++n_expected;
    const Centroid c = RefineCentroid(cap_gray, p.x, p.y, window, search);
    if (c.ok) out.push_back({static_cast<int>(i), c});
    if (c.occluded && occluded) ++*occluded;
  }
  if (expected) *expected = n_expected;
  return out;
}

// Singular values of the 2x2 part of an affine map (largest first).
std::array<double, 2> SingularValues(const cv::Matx23d& a) {
  cv::Mat m = (cv::Mat_<double>(2, 2) << a(0, 0), a(0, 1), a(1, 0), a(1, 1)), w;
  cv::SVD::compute(m, w, cv::SVD::NO_UV);
  return {w.at<double>(0), w.at<double>(1)};
}

struct DotPair {
  std::array<cv::Point2d, 3> ref, cap;  // per channel
};

// Step 2's problem: pose, axis offset, per-channel magnifications and the
// camera's radial distortion (kappa, fitted when `fit_kappa`).
struct MagnificationFit {
  double pose[3] = {0, 0, 0};
  double axis_offset = 0;
  double m[3][2];
  double kappa[2] = {0, 0};  // RadialUndistortion's kappa1, kappa2
  bool fit_kappa = false;
  RadialUndistortion undistort;
  bool converged = false;
  std::vector<double> residuals;  // rx, ry per pair and channel
};

// The inverse of RadialUndistortion (fixed point; kappa1 rho^2 is a few per cent).
cv::Point2d Distort(const RadialUndistortion& u, const double* kappa, const cv::Point2d& q) {
  cv::Point2d x = q;
  for (int i = 0; i < 6; ++i) {
    const double dx = x.x - u.px, dy = x.y - u.py, rho2 = (dx * dx + dy * dy) / u.r2;
    const double f = 1 + kappa[0] * rho2 + kappa[1] * rho2 * rho2;
    x = {u.px + (q.x - u.px) / f, u.py + (q.y - u.py) / f};
  }
  return x;
}

// Where the fitted model puts reference pixel (x, y) of channel `ch` in the
// capture, both as photographed (distorted).
cv::Point2d MapToCapture(const MagnificationFit& fit, const cv::Point2d& c, double axis_rad, int ch, double x,
                         double y) {
  const LensMagnificationResidual model(0, 0, 0, 0, c.x, c.y, axis_rad, fit.undistort);
  double ux, uy, p[2];
  fit.undistort(x, y, fit.kappa, ux, uy);
  model.Map(fit.pose, &fit.axis_offset, fit.m[ch], ux, uy, p);
  return Distort(fit.undistort, fit.kappa, {p[0], p[1]});
}

void SolveMagnification(const std::vector<DotPair>& pairs, const cv::Point2d& c, double axis_rad,
                        double axis_prior_rad, double kappa_prior, double sigma_px, bool robust,
                        MagnificationFit& fit, ceres::Problem* keep = nullptr) {
  ceres::Problem local;
  ceres::Problem& problem = keep ? *keep : local;
  for (const DotPair& p : pairs)
    for (int ch = 0; ch < 3; ++ch) {
      ceres::LossFunction* loss = robust
                                      ? static_cast<ceres::LossFunction*>(new ceres::HuberLoss(3 * sigma_px))
                                      : static_cast<ceres::LossFunction*>(new ceres::CauchyLoss(1.0));
      problem.AddResidualBlock(
          LensMagnificationResidual::Create(p.ref[ch].x, p.ref[ch].y, p.cap[ch].x, p.cap[ch].y, c.x, c.y,
                                            axis_rad, fit.undistort),
          loss, fit.pose, &fit.axis_offset, fit.m[ch], fit.kappa);
    }
  if (fit.fit_kappa)
    problem.AddResidualBlock(DistortionPriorResidual::Create(kappa_prior / sigma_px), nullptr, fit.kappa);
  else
    problem.SetParameterBlockConstant(fit.kappa);
  // The prior in px units (dphi sigma_px / sigma_phi), so that scaling the
  // covariance by sigma_px^2 leaves it the stated prior.
  problem.AddResidualBlock(AxisPriorResidual::Create(axis_prior_rad / sigma_px), nullptr, &fit.axis_offset);
  ceres::Solver::Options options;
  options.linear_solver_type = ceres::DENSE_QR;
  options.max_num_iterations = 200;
  options.function_tolerance = 1e-12;
  options.parameter_tolerance = 1e-12;
  ceres::Solver::Summary summary;
  ceres::Solve(options, &problem, &summary);
  fit.converged = summary.termination_type == ceres::CONVERGENCE;
  fit.residuals.clear();
  for (const DotPair& p : pairs)
    for (int ch = 0; ch < 3; ++ch) {
      LensMagnificationResidual r(p.ref[ch].x, p.ref[ch].y, p.cap[ch].x, p.cap[ch].y, c.x, c.y, axis_rad,
                                  fit.undistort);
      double res[2];
      r(fit.pose, &fit.axis_offset, fit.m[ch], fit.kappa, res);
      fit.residuals.push_back(res[0]);
      fit.residuals.push_back(res[1]);
    }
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

// ---- Step 0: the inputs, and the images every step works on ----------------------------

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

// The camera's tone curve as fitted to the chart's step wedge (step 0c): the
// map u from the images' values d (decoded as sRGB) to linear light,
// log u = g1 log d + g2 (log d)^2 inside the wedge's range (widened by one
// in log d), continued there with its end slopes; cov: (g1, g2)'s covariance.
struct ToneCurve {
  double g1 = 1, g2 = 0, lo = 0, hi = 0;
  std::array<double, 3> cubic{1, 0, 0};  // the same fit with an L^3 term: the truncation's measure
  cv::Matx22d cov = cv::Matx22d::zeros();
  bool fitted = false;
  double LogU(double l) const {
    const double c = std::clamp(l, lo, hi);
    return g1 * c + g2 * c * c + (g1 + 2 * g2 * c) * (l - c);
  }
  // d log u / d log d at l = log d: the curve's gain on a relative error of d.
  double Slope(double l) const { return fitted ? g1 + 2 * g2 * std::clamp(l, lo, hi) : 1.0; }
  cv::Mat Apply(const cv::Mat& m) const {
    cv::Mat out = m.clone().reshape(1);  // one float per element, whatever the channels
    out.forEach<float>(
        [&](float& v, const int*) { v = static_cast<float>(std::exp(LogU(std::log(std::max(v, 1e-6f))))); });
    return out.reshape(m.channels());
  }
};

struct Images {
  cv::Mat reference, capture;           // linear RGB, the JPEG colour rounding undone where it could be
  cv::Mat ref_gray, cap_gray;           // their channel means
  std::vector<cv::Mat> ref_ch, cap_ch;  // their channels: the fiducial centroids
  std::vector<cv::Mat> ref_gain_ch, cap_gain_ch;  // the channels as decoded: the gain
  cv::Mat ref_input, cap_input;                   // as given (8-bit levels, if any): the quantisation term
  ToneCurve tone;                                 // step 0c
};

// JPEG inputs: the decoder's rounded colour conversion undone (jpeg_colour.h)
// where it can be inverted for nearly every pixel, else left with a warning.
Images PrepareImages(const cv::Mat& reference_in, const cv::Mat& capture_in, const CalibrationOptions& opt,
                     LensCalibration& out) {
  Images im;
  im.reference = reference_in, im.capture = capture_in;
  im.ref_input = reference_in, im.cap_input = capture_in;
  if (opt.jpeg_systematics && opt.undo_jpeg_colour) {
    const JpegColourResult r = UndoJpegColourRounding(reference_in), q = UndoJpegColourRounding(capture_in);
    out.jpeg_colour_undone = {r.undone_fraction, q.undone_fraction};
    if (r.undone_fraction >= kMinUndoneFraction && q.undone_fraction >= kMinUndoneFraction) {
      im.reference = r.linear, im.capture = q.linear;
    } else {
      out.warnings.push_back(
          "the images do not decode like libjpeg's JPEGs (colour rounding invertible for " +
          Fmt(100 * r.undone_fraction, 3) + " % / " + Fmt(100 * q.undone_fraction, 3) +
          " % of the pixels): their colour rounding was left as it is, and the dispersion may be "
          "biased by it");
      out.jpeg_colour_undone = {0, 0};
    }
  }
  const bool undone = im.reference.data != reference_in.data;
  if (opt.camera) {  // the camera's distortion undone (camera_optics.h), after the JPEG colour rounding
    im.reference = Undistort(im.reference, *opt.camera), im.capture = Undistort(im.capture, *opt.camera);
    out.undistorted = true;
  }
  im.ref_gray = Gray(im.reference), im.cap_gray = Gray(im.capture);
  cv::split(im.reference, im.ref_ch);
  cv::split(im.capture, im.cap_ch);
  // The gain comes from the images as decoded: undoing the colour rounding
  // is for the fringes (jpeg_colour.h); on flat white it would only swap one
  // rounding of the chroma for another, and the gain's JPEG floor covers that.
  // (Split into fresh vectors: cv::split writes into Mats of the right size.)
  if (!undone) {
    im.ref_gain_ch = im.ref_ch, im.cap_gain_ch = im.cap_ch;
  } else {
    cv::split(opt.camera ? Undistort(reference_in, *opt.camera) : reference_in, im.ref_gain_ch);
    cv::split(opt.camera ? Undistort(capture_in, *opt.camera) : capture_in, im.cap_gain_ch);
  }
  return im;
}

// ---- Step 1: fiducials in the reference, matched in the capture, centroided per channel --

struct ReferenceDots {
  std::vector<cv::Point2d> pts;                               // centres in the reference, px
  std::vector<double> radii;                                  // px
  cv::Matx23d layout_to_ref = cv::Matx23d(1, 0, 0, 0, 1, 0);  // layout pixel -> reference pixel
};

// The layout's fiducials refined in the reference; those that agree with the
// layout's affine fit (a blob of print may not).
ReferenceDots LayoutDotsInReference(const ChartLayout& l, const cv::Mat& ref_gray) {
  ReferenceDots d;
  Require(!l.fiducials.empty(), "calibration: the chart layout lists no fiducials");
  const double s = ref_gray.cols / static_cast<double>(l.width);
  Require(std::abs(ref_gray.rows - s * l.height) < 0.01 * ref_gray.rows + 1,
          "calibration: the layout's chart (" + std::to_string(l.width) + "x" + std::to_string(l.height) +
              ") does not have the reference's aspect ratio");
  d.layout_to_ref = cv::Matx23d(s, 0, (s - 1) / 2, 0, s, (s - 1) / 2);
  std::vector<cv::Point2d> from, to;
  for (const auto& f : l.fiducials) {
    const cv::Point2d p = Apply(d.layout_to_ref, {f.x, f.y});
    const double r = f.radius_px * s;
    const Centroid ct = RefineCentroid(ref_gray, p.x, p.y, 1.5 * r + 3, 1.5 * r + 3);
    if (!ct.ok) continue;
    from.emplace_back(f.x, f.y);
    to.emplace_back(ct.x, ct.y);
    d.radii.push_back(r);
  }
  Require(to.size() >= 3, "calibration: none of the layout's " + std::to_string(l.fiducials.size()) +
                              " fiducials is in the reference image: is it the chart of this layout?");
  d.layout_to_ref = FitAffine(from, to);
  for (size_t i = 0; i < to.size(); ++i)
    if (cv::norm(Apply(d.layout_to_ref, from[i]) - to[i]) < 2.0) d.pts.push_back(to[i]);
  return d;
}

// 1a. The reference's fiducials: the layout's, refined there, or detected.
ReferenceDots FindReferenceDots(const cv::Mat& ref_gray, const CalibrationOptions& opt) {
  ReferenceDots d;
  if (opt.layout) {
    d = LayoutDotsInReference(*opt.layout, ref_gray);
  } else {
    for (const Fiducial& f : DetectFiducials(ref_gray)) {
      d.pts.emplace_back(f.x, f.y);
      d.radii.push_back(f.radius_px);
    }
  }
  Require(!d.pts.empty(), "calibration: no fiducials (dark round dots) found in the reference image");
  Require(static_cast<int>(d.pts.size()) >= opt.min_matched,
          "calibration: only " + std::to_string(d.pts.size()) + " fiducials found in the reference image, " +
              std::to_string(opt.min_matched) + " needed");
  return d;
}

// The focal length in the reference's pixels: the option, else the layout's
// (in its own pixels) times the layout-to-reference scale; 0 when unknown.
double FocalLength(const CalibrationOptions& opt, const ReferenceDots& d, cv::Size) {
  if (opt.focal_px) return *opt.focal_px;
  if (!opt.layout || !(opt.layout->focal_px > 0)) return 0;
  const double scale = std::sqrt(std::abs(d.layout_to_ref(0, 0) * d.layout_to_ref(1, 1) -
                                          d.layout_to_ref(0, 1) * d.layout_to_ref(1, 0)));
  return opt.layout->focal_px * scale;
}

// Windows: wide enough for a dot blurred by a few radii, clear of its neighbours.
struct DotWindows {
  double r_dot = 0;        // median dot radius, px
  double search = 0;       // how far from its predicted place a dot is looked for
  double max_window = 0;   // the widest window clear of the neighbours' rings
  double wide_window = 0;  // the matching window
};

DotWindows WindowsFor(const ReferenceDots& d) {
  DotWindows w;
  w.r_dot = Median(d.radii);
  const double spacing = MedianNearestSpacing(d.pts);
  w.search = 0.3 * spacing;
  w.max_window = std::max(w.r_dot + 2, 0.5 * spacing - kRingReachPx - 2);
  w.wide_window = std::min(w.max_window, std::max(2.5 * w.r_dot, w.r_dot + 12));
  return w;
}

// 1c. Mass consistency (blurred dots keep their mass), an affine fit,
// outliers beyond five robust sigmas out, the affine map refitted.
void RefineMatches(const cv::Mat& ref_gray, const std::vector<cv::Point2d>& ref_pts, double wide_window,
                   std::vector<Found>& f, cv::Matx23d& affine) {
  std::vector<double> ratio;
  std::vector<Centroid> ref_c(ref_pts.size());
  // Mass relative to the local background: vignetting scales both alike.
  auto relative_mass = [](const Centroid& c) { return c.mass / std::max(1e-6, c.background); };
  for (const Found& m : f) {
    ref_c[m.ref] = RefineCentroid(ref_gray, ref_pts[m.ref].x, ref_pts[m.ref].y, wide_window);
    if (ref_c[m.ref].ok) ratio.push_back(relative_mass(m.cap) / relative_mass(ref_c[m.ref]));
  }
  const double med = Median(ratio);
  std::erase_if(f, [&](const Found& m) {
    if (!ref_c[m.ref].ok) return true;
    const double r = relative_mass(m.cap) / relative_mass(ref_c[m.ref]);
    return !(r > 0.6 * med && r < 1.6 * med);
  });
  if (f.size() < 3) return;
  std::vector<cv::Point2d> s, d;
  for (const Found& m : f) s.push_back(ref_pts[m.ref]), d.emplace_back(m.cap.x, m.cap.y);
  affine = FitAffine(s, d);
  std::vector<double> res;
  for (size_t i = 0; i < f.size(); ++i) res.push_back(cv::norm(Apply(affine, s[i]) - d[i]));
  const double gate = std::max(2.0, Median(res) + 5 * RobustSigma(res));
  std::vector<cv::Point2d> s2, d2;
  for (size_t i = 0; i < f.size(); ++i)
    if (res[i] <= gate) s2.push_back(s[i]), d2.push_back(d[i]);
  if (s2.size() >= 3) affine = FitAffine(s2, d2);
}

struct Matches {
  std::vector<Found> found;
  cv::Matx23d affine;  // reference -> capture, fitted to the matches
  int expected = 0;    // reference dots whose predicted place lies inside the capture
  int occluded = 0;    // of those, the ones whose background ring is not paper (fiducials.h)
};

// 1b-1c. Coarse alignment (ECC from the nominal lens, or the nominal lens
// itself, whichever finds more dots), matching, and a second look with the
// matches' affine map.
Matches MatchInCapture(const Images& im, const ReferenceDots& d, const DotWindows& w,
                       const cv::Matx23d& nominal, const CalibrationOptions& opt) {
  Matches m;
  // The identity too: a capture without the lens (refused later, by its v) still matches.
  for (const cv::Matx23d& a :
       {EccAlign(im.ref_gray, im.cap_gray, nominal), nominal, cv::Matx23d(1, 0, 0, 0, 1, 0)}) {
    int e = 0;
    std::vector<Found> f = FindInCapture(im.cap_gray, d.pts, a, w.wide_window, w.search, &e);
    if (f.size() > m.found.size()) m.found = std::move(f), m.expected = e;
  }
  m.affine = nominal;
  Require(static_cast<int>(m.found.size()) >= opt.min_matched,
          "calibration: only " + std::to_string(m.found.size()) + " of the reference's " +
              std::to_string(d.pts.size()) + " fiducials were found in the capture (" +
              std::to_string(opt.min_matched) + " needed): no fiducials there, or not the same chart");
  RefineMatches(im.ref_gray, d.pts, w.wide_window, m.found, m.affine);
  m.found = FindInCapture(im.cap_gray, d.pts, m.affine, w.wide_window, std::min(w.search, 6.0), &m.expected,
                          &m.occluded);
  RefineMatches(im.ref_gray, d.pts, w.wide_window, m.found, m.affine);
  Require(static_cast<int>(m.found.size()) >= opt.min_matched &&
              m.found.size() >= opt.min_matched_fraction * m.expected,
          "calibration: only " + std::to_string(m.found.size()) + " of the " + std::to_string(m.expected) +
              " fiducials expected in the capture were found there: is it a capture of the same chart?");
  return m;
}

struct Blur {
  std::array<double, 2> sv{};               // singular values of the matches' affine map
  double capture_px = 0, reference_px = 0;  // blur radii
  double capture_std_px = 0;                // the capture's blur radius's standard error
  double ref_window = 0, cap_window = 0;    // the centroid windows that hold a blurred dot
};

// Blur of the capture from the dots' second moments: trace(cap) =
// trace(ref) (M_a^2 + M_p^2) / 2 + trace(PSF); a pillbox of radius b has trace b^2 / 2.
Blur EstimateBlur(const Images& im, const ReferenceDots& d, const DotWindows& w, const Matches& m) {
  Blur b;
  b.sv = SingularValues(m.affine);
  std::vector<double> blur_trace, ref_trace;
  for (const Found& f : m.found) {
    const Centroid r = RefineCentroid(im.ref_gray, d.pts[f.ref].x, d.pts[f.ref].y, w.wide_window);
    if (!r.ok) continue;
    blur_trace.push_back(f.cap.variance_px2 - r.variance_px2 * (b.sv[0] * b.sv[0] + b.sv[1] * b.sv[1]) / 2);
    ref_trace.push_back(r.variance_px2 - w.r_dot * w.r_dot / 2);
  }
  b.capture_px = std::sqrt(2 * std::max(0.0, Median(blur_trace)));
  b.reference_px = std::sqrt(2 * std::max(0.0, Median(ref_trace)));
  // The median's standard error (1.25 sigma / sqrt(n)), carried to the radius: db = dt / b.
  const double trace_se = 1.25 * RobustSigma(blur_trace) / std::sqrt(std::max<size_t>(1, blur_trace.size()));
  b.capture_std_px = trace_se / std::max(0.5, b.capture_px);
  b.ref_window = std::min(w.max_window, w.r_dot + 1.3 * b.reference_px + 3);
  b.cap_window = std::min(w.max_window, b.sv[0] * (w.r_dot + 1.3 * b.reference_px) + 1.3 * b.capture_px + 3);
  return b;
}

// 1d. Per-channel sub-pixel centroids of the matched dots (those centroided in every channel).
std::vector<DotPair> ChannelCentroids(const Images& im, const ReferenceDots& d, const Matches& m,
                                      const Blur& b, int min_matched, LensCalibration& out) {
  std::vector<DotPair> pairs;
  int occluded = m.occluded;
  for (const Found& f : m.found) {
    DotPair p;
    bool ok = true, cut = false;
    for (int ch = 0; ch < 3 && ok; ++ch) {
      const Centroid r = RefineCentroid(im.ref_ch[ch], d.pts[f.ref].x, d.pts[f.ref].y, b.ref_window);
      const Centroid q = RefineCentroid(im.cap_ch[ch], f.cap.x, f.cap.y, b.cap_window);
      ok = r.ok && q.ok;
      cut = r.occluded || q.occluded;
      p.ref[ch] = {r.x, r.y}, p.cap[ch] = {q.x, q.y};
    }
    if (ok) pairs.push_back(p);
    occluded += cut;
  }
  out.fiducials_occluded = occluded;
  out.fiducials_lost = std::max(0, m.expected - static_cast<int>(pairs.size()));
  if (out.fiducials_lost > 0)
    out.warnings.push_back(
        std::to_string(out.fiducials_lost) + " of the " + std::to_string(m.expected) +
        " fiducials expected in the capture were left out, not centroided (" + std::to_string(occluded) +
        " with something other than paper across their background ring: an occluder's edge, "
        "glare; the rest not found where the chart's other dots put them)");
  Require(static_cast<int>(pairs.size()) >= min_matched,
          "calibration: only " + std::to_string(pairs.size()) +
              " fiducials could be centroided in every channel");
  return pairs;
}

// 1e. The measured blur against the nominal lens's defocus: a geometric
// pillbox of radius f D |F M| / 2 per meridian (f the focal length in px, D
// the aperture diameter, F M the effective power), whose second moments
// give the radius sqrt((b_axis^2 + b_across^2) / 2) that EstimateBlur
// measures. They agree within 3 standard errors of the measurement plus
// CalibrationOptions::blur_tolerance of the expectation plus 0.5 px (aperture
// and focus not exactly known, diffraction, the windows' truncation of the
// blurred dots' tails), plus 2 px for JPEG inputs. A wrong nominal power (or no lens) breaks that:
// warned, refused with `strict_blur`.
void CheckBlur(const Blur& b, const TrialLens& lens, double focal_px, const CalibrationOptions& opt,
               LensCalibration& out) {
  if (!(focal_px > 0) || !(opt.camera_pupil_mm > 0)) {
    out.warnings.push_back(
        "the blur was not checked against the nominal lens: the focal length in pixels is not "
        "known (no layout, no --focal-px)");
    return;
  }
  const double px_per_d = 0.5 * focal_px * opt.camera_pupil_mm * 1e-3;
  const double ba = px_per_d * std::abs(EffectivePower(lens.PowerAlongAxis(), lens.vertex_m));
  const double bp = px_per_d * std::abs(EffectivePower(lens.PowerAcrossAxis(), lens.vertex_m));
  out.blur_expected_px = std::sqrt((ba * ba + bp * bp) / 2);
  out.blur_std_px = b.capture_std_px;
  // JPEG's 8 x 8 quantisation widens a blurred, low-contrast dot's second
  // moments more than a sharp one's: measured up to +1.4 px on validate's
  // captures (JPEG 90, the -0.5 D cylinder's 3.2 px blur); 2 px allowed.
  const double allowed = 3 * b.capture_std_px + opt.blur_tolerance * out.blur_expected_px + 0.5 +
                         (opt.jpeg_systematics ? 2.0 : 0.0);
  out.blur_agrees = std::abs(b.capture_px - out.blur_expected_px) <= allowed;
  if (out.blur_agrees) return;
  const std::string message = "the capture's blur (radius " + Fmt(b.capture_px, 3) + " +- " +
                              Fmt(b.capture_std_px, 2) + " px) disagrees with the nominal lens's defocus (" +
                              Fmt(out.blur_expected_px, 3) + " px for " + Fmt(lens.sphere_D) + " " +
                              Fmt(lens.cylinder_D) + " D at an aperture of " + Fmt(opt.camera_pupil_mm) +
                              " mm, allowed +- " + Fmt(allowed, 2) +
                              " px): is the nominal lens right, and the capture taken through it?";
  Require(!opt.strict_blur, "calibration: " + message + " (refused: --strict)");
  out.warnings.push_back(message);
}

// ---- Step 2: magnification per channel and meridian, pose and axis offset ---------------

// The fit's start: the matches' affine map read along and across the axis,
// and the shift it gives the optical centre.
MagnificationFit StartFromAffine(const cv::Matx23d& affine, double axis_rad, const cv::Point2d& c) {
  MagnificationFit fit;
  const cv::Vec2d u(std::cos(axis_rad), -std::sin(axis_rad)), w(std::sin(axis_rad), std::cos(axis_rad));
  const cv::Matx22d a(affine(0, 0), affine(0, 1), affine(1, 0), affine(1, 1));
  const double m_a = u.dot(a * u), m_p = w.dot(a * w);
  for (auto& m : fit.m) m[0] = m_a, m[1] = m_p;
  const cv::Matx22d lens_a =
      cv::Matx22d(m_a * u[0] * u[0] + m_p * w[0] * w[0], m_a * u[0] * u[1] + m_p * w[0] * w[1],
                  m_a * u[0] * u[1] + m_p * w[0] * w[1], m_a * u[1] * u[1] + m_p * w[1] * w[1]);
  const cv::Vec2d at_c = cv::Vec2d(Apply(affine, c).x - c.x, Apply(affine, c).y - c.y);
  const cv::Vec2d t = lens_a.inv() * at_c;
  fit.pose[0] = t[0], fit.pose[1] = t[1];
  return fit;
}

// A Cauchy pass, then Huber at three robust sigmas, then without the dots
// beyond five, that last one into `problem` (for the covariance). Returns the
// residuals' robust sigma.
double SolveMagnificationPasses(std::vector<DotPair>& pairs, const cv::Point2d& c, double axis_rad,
                                const CalibrationOptions& opt, MagnificationFit& fit,
                                ceres::Problem& problem) {
  const double prior = opt.axis_prior_deg * kDeg, kp = opt.distortion_prior;
  SolveMagnification(pairs, c, axis_rad, prior, kp, 0.1, false, fit);
  double sigma = std::max(1e-3, RobustSigma(fit.residuals));
  SolveMagnification(pairs, c, axis_rad, prior, kp, sigma, true, fit);
  sigma = std::max(1e-3, RobustSigma(fit.residuals));
  std::vector<DotPair> kept;
  for (size_t i = 0; i < pairs.size(); ++i) {
    bool ok = true;
    for (int k = 0; k < 6; ++k) ok = ok && std::abs(fit.residuals[6 * i + k]) <= 5 * sigma;
    if (ok) kept.push_back(pairs[i]);
  }
  if (static_cast<int>(kept.size()) >= opt.min_matched) pairs = std::move(kept);
  SolveMagnification(pairs, c, axis_rad, prior, kp, sigma, true, fit, &problem);
  return std::max(1e-3, RobustSigma(fit.residuals));
}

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

// Step 2's distortion: fitted about the image centre where no camera model
// undistorted the photographs.
void SetUpDistortion(MagnificationFit& fit, cv::Size size, const CalibrationOptions& opt) {
  fit.undistort = {(size.width - 1) / 2.0, (size.height - 1) / 2.0,
                   0.25 * (double(size.width) * size.width + double(size.height) * size.height)};
  fit.fit_kappa = opt.fit_distortion && !opt.camera;
  fit.kappa[0] = fit.kappa[1] = 0;
}

// Step 2: the fit, refused when its rms residual shows another chart; its
// values and standard errors into `out`: statistical (the residuals' sigma,
// the distortion held), the distortion's share (fitted: the covariance with
// it free less that with it held; a camera model: its k1 tolerance) and the
// JPEG floors (each a part of Estimate::budget).
MagnificationFit FitMagnification(std::vector<DotPair>& pairs, const cv::Matx23d& affine,
                                  const cv::Point2d& c, double axis_rad, const std::array<double, 2>& power,
                                  cv::Size size, double focal_px, const CalibrationOptions& opt,
                                  LensCalibration& out) {
  MagnificationFit fit = StartFromAffine(affine, axis_rad, c);
  SetUpDistortion(fit, size, opt);
  ceres::Problem problem;
  const double sigma = SolveMagnificationPasses(pairs, c, axis_rad, opt, fit, problem);
  out.fiducials_matched = static_cast<int>(pairs.size());
  double ss = 0;
  for (double r : fit.residuals) ss += r * r;
  out.rms_residual_px = std::sqrt(2 * ss / fit.residuals.size());  // per dot, both coordinates
  Require(out.rms_residual_px <= opt.max_rms_px,
          "calibration: the capture does not fit the reference (rms residual " + Fmt(out.rms_residual_px) +
              " px over " + std::to_string(pairs.size()) + " fiducials, limit " + Fmt(opt.max_rms_px) +
              " px): is it a capture of the same chart?");
  // Residuals are smaller than the errors by the degrees of freedom the fit used (10 parameters, 11 with
  // kappa).
  const double n_res = static_cast<double>(fit.residuals.size());
  const double sigma_errors = sigma * std::sqrt(n_res / std::max(1.0, n_res - 10 - 2.0 * fit.fit_kappa));
  std::vector<std::pair<double*, int>> blocks = {
      {fit.pose, 3}, {&fit.axis_offset, 1}, {fit.m[0], 2}, {fit.m[1], 2}, {fit.m[2], 2}};
  std::vector<std::vector<double>> sd, held;
  if (fit.fit_kappa) blocks.push_back({fit.kappa, 2});
  bool cov_ok = BlockStd(problem, blocks, sigma_errors, sd);
  if (fit.fit_kappa && cov_ok) {
    problem.SetParameterBlockConstant(fit.kappa);
    blocks.pop_back();
    cov_ok = BlockStd(problem, blocks, sigma_errors, held);
  } else {
    held = sd;
  }
  if (!cov_ok) {
    out.warnings.push_back("the magnification covariance could not be computed (rank deficient)");
    sd.assign(6, std::vector<double>(3, kNaN)), held = sd;
  }
  out.converged = fit.converged && cov_ok;
  out.translation_px = {Estimate{fit.pose[0], held[0][0]}, Estimate{fit.pose[1], held[0][1]}};
  out.rotation_deg = {fit.pose[2] / kDeg, held[0][2] / kDeg};
  out.axis_offset_deg = {fit.axis_offset / kDeg, held[1][0] / kDeg};
  out.distortion = {fit.kappa[0], fit.fit_kappa ? sd[5][0] : 0.0, fit.fit_kappa};
  out.distortion_kappa2 = {fit.kappa[1], fit.fit_kappa ? sd[5][1] : 0.0, fit.fit_kappa};
  const double f2 = focal_px * focal_px / fit.undistort.r2;  // (f / R)^2
  out.distortion_k1 = focal_px > 0 ? -fit.kappa[0] * f2 : kNaN;
  out.distortion_k2 =
      focal_px > 0 ? 3 * out.distortion_k1 * out.distortion_k1 - fit.kappa[1] * f2 * f2 : kNaN;
  const auto floor = JpegMagnificationFloor(fit, power, pairs.size(), out.chart_distance_m, opt);
  for (int ch = 0; ch < 3; ++ch)
    for (int k = 0; k < 2; ++k) {
      Estimate& e = out.magnification[ch][k];
      e.value = fit.m[ch][k];
      e.budget = {};
      e.budget.statistical = held[2 + ch][k];
      e.budget.distortion =
          opt.camera
              ? CameraModelDistortionTerm(fit.m[ch][k], pairs, *opt.camera, opt.camera_k1_tolerance)
              : std::sqrt(std::max(0.0, sd[2 + ch][k] * sd[2 + ch][k] - held[2 + ch][k] * held[2 + ch][k]));
      e.budget.jpeg = floor[ch][k];
      e.std = e.budget.Total();
    }
  return fit;
}

// ---- Step 4: gain per channel from white cells clear of ink -----------------------------

constexpr int kCell = 16;  // px: cells of up to 16 x 16 reference pixels

// The layout's white patches in the reference, shrunk by what ink margin
// the layout does not already keep, split evenly into cells of at most kCell px.
std::vector<cv::Rect> LayoutWhiteCells(const ChartLayout& layout, const cv::Matx23d& layout_to_ref,
                                       cv::Size size, int margin) {
  std::vector<cv::Rect> cells;
  const int shrink = std::max(0, margin - static_cast<int>(std::floor(layout.margin_px)));
  for (const WhitePatch& p : layout.white_patches) {
    const cv::Rect2d r(p.x, p.y, p.w, p.h);  // pixels [x, x + w) x [y, y + h)
    const cv::Point2d a = Apply(layout_to_ref, r.tl()), b = Apply(layout_to_ref, r.br());
    cv::Rect box(cv::Point(static_cast<int>(std::ceil(std::min(a.x, b.x))) + shrink,
                           static_cast<int>(std::ceil(std::min(a.y, b.y))) + shrink),
                 cv::Point(static_cast<int>(std::floor(std::max(a.x, b.x))) - shrink,
                           static_cast<int>(std::floor(std::max(a.y, b.y))) - shrink));
    box &= cv::Rect(0, 0, size.width, size.height);
    if (box.width < 2 || box.height < 2) continue;
    const int nx = (box.width + kCell - 1) / kCell, ny = (box.height + kCell - 1) / kCell;
    for (int iy = 0; iy < ny; ++iy)
      for (int ix = 0; ix < nx; ++ix)
        cells.emplace_back(cv::Point(box.x + ix * box.width / nx, box.y + iy * box.height / ny),
                           cv::Point(box.x + (ix + 1) * box.width / nx, box.y + (iy + 1) * box.height / ny));
  }
  return cells;
}

// Bare paper (no layout): within 15 % of the local white, on paper (not a
// darker frame), more than `margin` from any ink; cells of kCell x kCell px
// wholly on it.
std::vector<cv::Rect> PaperWhiteCells(const cv::Mat& ref_gray, double r_dot, int margin) {
  const int k = 2 * static_cast<int>(std::ceil(3 * r_dot)) + 1;
  cv::Mat local_white;
  cv::dilate(ref_gray, local_white, cv::getStructuringElement(cv::MORPH_RECT, {k, k}));
  std::vector<double> whites;
  for (int y = 0; y < local_white.rows; y += 9)
    for (int x = 0; x < local_white.cols; x += 9) whites.push_back(local_white.at<float>(y, x));
  std::sort(whites.begin(), whites.end());
  const double paper = whites[static_cast<size_t>(0.99 * (whites.size() - 1))];
  cv::Mat white_mask(ref_gray.size(), CV_8UC1, cv::Scalar(0));
  for (int y = 0; y < ref_gray.rows; ++y)
    for (int x = 0; x < ref_gray.cols; ++x)
      if (ref_gray.at<float>(y, x) > 0.85 * local_white.at<float>(y, x) &&
          local_white.at<float>(y, x) > 0.5 * paper)
        white_mask.at<uint8_t>(y, x) = 255;
  // Outside the frame counts as ink: the capture may show what lies beyond the reference's edge.
  cv::erode(white_mask, white_mask,
            cv::getStructuringElement(cv::MORPH_ELLIPSE, {2 * margin + 1, 2 * margin + 1}), {-1, -1}, 1,
            cv::BORDER_CONSTANT, cv::Scalar(0));
  std::vector<cv::Rect> cells;
  for (int y0 = 0; y0 + kCell <= ref_gray.rows; y0 += kCell)
    for (int x0 = 0; x0 + kCell <= ref_gray.cols; x0 += kCell)
      if (cv::countNonZero(white_mask(cv::Rect(x0, y0, kCell, kCell))) == kCell * kCell)
        cells.emplace_back(x0, y0, kCell, kCell);
  return cells;
}

// One white cell: its mean per channel in the reference and, where the
// fitted model maps it, in the capture, and its centre in each.
struct WhiteCell {
  std::array<double, 3> ref{}, cap{};
  cv::Point2d at_ref, at_cap;
};

// Each cell's mean in the reference and, bilinearly where the fitted model
// maps it, in the capture; cells that leave the capture are dropped.
std::vector<WhiteCell> WhiteCellMeans(const std::vector<cv::Rect>& cell_rects, const Images& im,
                                      const MagnificationFit& fit, const cv::Point2d& c, double axis_rad) {
  std::vector<WhiteCell> cells;
  for (const cv::Rect& cell : cell_rects) {
    WhiteCell w;
    bool inside = true;
    for (int ch = 0; ch < 3 && inside; ++ch) {
      for (int y = cell.y; y < cell.y + cell.height && inside; ++y)
        for (int x = cell.x; x < cell.x + cell.width; ++x) {
          const cv::Point2d at = MapToCapture(fit, c, axis_rad, ch, x, y);
          const double p[2] = {at.x, at.y};
          if (!InsideWithMargin(at, im.capture.size(), 1)) {
            inside = false;
            break;
          }
          const int ix = static_cast<int>(std::floor(p[0])), iy = static_cast<int>(std::floor(p[1]));
          const double fx = p[0] - ix, fy = p[1] - iy;
          const cv::Mat& q = im.cap_gain_ch[ch];
          w.cap[ch] += (1 - fy) * ((1 - fx) * q.at<float>(iy, ix) + fx * q.at<float>(iy, ix + 1)) +
                       fy * ((1 - fx) * q.at<float>(iy + 1, ix) + fx * q.at<float>(iy + 1, ix + 1));
          w.ref[ch] += im.ref_gain_ch[ch].at<float>(y, x);
        }
    }
    if (!inside) continue;
    for (int ch = 0; ch < 3; ++ch) w.ref[ch] /= cell.area(), w.cap[ch] /= cell.area();
    w.at_ref = {cell.x + (cell.width - 1) / 2.0, cell.y + (cell.height - 1) / 2.0};
    w.at_cap = MapToCapture(fit, c, axis_rad, 1, w.at_ref.x, w.at_ref.y);
    cells.push_back(w);
  }
  return cells;
}

// A layout rectangle [x, x + w) x [y, y + h) in the reference's pixels, whole pixels inside it.
cv::Rect LayoutRectInReference(const cv::Rect2d& r, const cv::Matx23d& layout_to_ref, cv::Size size) {
  const cv::Point2d a = Apply(layout_to_ref, r.tl()), b = Apply(layout_to_ref, r.br());
  const cv::Rect box(cv::Point(static_cast<int>(std::ceil(std::min(a.x, b.x))),
                               static_cast<int>(std::ceil(std::min(a.y, b.y)))),
                     cv::Point(static_cast<int>(std::floor(std::max(a.x, b.x))),
                               static_cast<int>(std::floor(std::max(a.y, b.y)))));
  return box & cv::Rect(0, 0, size.width, size.height);
}

// 0c. The camera's tone curve from the chart's grey step wedge (the layout's
// grey_steps), in the reference, which sees it untouched: each step's mean
// (its middle half) against the paper just above and below it (bands a
// quarter of a step high, a quarter step clear of it) gives u(d_step) / u(d_paper) = the
// step's reflectance, per channel (the white balance multiplies both); with
// log u = g1 L + g2 L^2 (L = log d) each is one linear equation in (g1, g2),
// solved by least squares (sRGB data give 1, 0). Both photographs are then
// mapped by u, so the gain sees linear light. Refused (left as it is, with a
// warning) when the curve is not increasing over the wedge's range.
void FitToneCurve(Images& im, const ReferenceDots& dots, const CalibrationOptions& opt,
                  LensCalibration& out) {
  if (!opt.layout || opt.layout->grey_steps.size() < 3) return;
  cv::Mat a(0, 2, CV_64F), b(0, 1, CV_64F);
  double lo = 0, hi = -1e9;
  for (const GreyStep& g : opt.layout->grey_steps) {
    const cv::Rect step = LayoutRectInReference({g.x + g.w / 4.0, g.y + g.h / 4.0, g.w / 2.0, g.h / 2.0},
                                                dots.layout_to_ref, im.reference.size());
    const cv::Rect above = LayoutRectInReference({g.x + g.w / 4.0, g.y - 0.5 * g.h, g.w / 2.0, 0.25 * g.h},
                                                 dots.layout_to_ref, im.reference.size());
    const cv::Rect below = LayoutRectInReference({g.x + g.w / 4.0, g.y + 1.25 * g.h, g.w / 2.0, 0.25 * g.h},
                                                 dots.layout_to_ref, im.reference.size());
    if (step.area() < 4 || above.area() < 4 || below.area() < 4) continue;
    const cv::Scalar ds = cv::mean(im.reference(step)), da = cv::mean(im.reference(above)),
                     db = cv::mean(im.reference(below));
    for (int ch = 0; ch < 3; ++ch) {
      if (!(ds[ch] > 1e-4 && da[ch] > ds[ch] && db[ch] > ds[ch])) continue;
      // The paper's level at the step: the bands either side, geometric mean
      // (a falloff's gradient across the step cancels).
      const double ls = std::log(ds[ch]), lp = 0.5 * (std::log(da[ch]) + std::log(db[ch]));
      a.push_back(cv::Mat(cv::Matx12d(ls - lp, ls * ls - lp * lp)));
      b.push_back(std::log(g.reflectance / opt.layout->white));
      lo = std::min(lo, ls), hi = std::max(hi, lp);
    }
  }
  if (a.rows < 6) {
    out.warnings.push_back(
        "the chart's step wedge could not be measured in the reference: the tone curve is taken as sRGB");
    return;
  }
  cv::Mat g, a3(a.rows, 3, CV_64F), g3;
  cv::solve(a, b, g, cv::DECOMP_SVD);
  for (int i = 0; i < a.rows; ++i) {  // (L_s^3 - L_p^3) from the two columns: L^3 = L (L^2)
    const double d1 = a.at<double>(i, 0), d2 = a.at<double>(i, 1);
    // L_s - L_p = d1, L_s^2 - L_p^2 = d2 = d1 (L_s + L_p): L_s + L_p = d2 / d1.
    const double sum = d2 / d1, ls = 0.5 * (sum + d1), lp = 0.5 * (sum - d1);
    a3.at<double>(i, 0) = d1, a3.at<double>(i, 1) = d2, a3.at<double>(i, 2) = ls * ls * ls - lp * lp * lp;
  }
  cv::solve(a3, b, g3, cv::DECOMP_SVD);
  ToneCurve t;
  t.cubic = {g3.at<double>(0), g3.at<double>(1), g3.at<double>(2)};
  t.g1 = g.at<double>(0), t.g2 = g.at<double>(1), t.lo = lo - 1, t.hi = hi + 1;
  const cv::Mat res = a * g - b;
  const double s2 = res.dot(res) / std::max(1, a.rows - 2);
  cv::Mat cov = (a.t() * a).inv(cv::DECOMP_SVD) * s2;
  t.cov = cv::Matx22d(cov.at<double>(0, 0), cov.at<double>(0, 1), cov.at<double>(1, 0), cov.at<double>(1, 1));
  if (!(t.g1 + 2 * t.g2 * t.lo > 0 && t.g1 + 2 * t.g2 * t.hi > 0)) {
    out.warnings.push_back("the tone curve fitted to the step wedge is not increasing: left as sRGB");
    return;
  }
  t.fitted = true;
  out.tone_curve = {t.g1, t.g2};
  out.tone_curve_fitted = true;
  out.tone_curve_rms = std::sqrt(s2);
  im.tone = t;
  const bool shared = im.ref_gain_ch[0].data == im.ref_ch[0].data;
  im.reference = t.Apply(im.reference), im.capture = t.Apply(im.capture);
  im.ref_gray = Gray(im.reference), im.cap_gray = Gray(im.capture);
  cv::split(im.reference, im.ref_ch);
  cv::split(im.capture, im.cap_ch);
  if (shared) {
    im.ref_gain_ch = im.ref_ch, im.cap_gain_ch = im.cap_ch;
  } else {
    for (auto* v : {&im.ref_gain_ch, &im.cap_gain_ch})
      for (cv::Mat& m : *v) m = t.Apply(m);
  }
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

// Vignetting (and any other falloff fixed to the camera): a smooth field F
// over the frame, 1, u, w, u^2, u w, w^2 and (u^2 + w^2)^2 in coordinates
// normalised by the half-diagonal about the centre, fitted by least squares
// to the reference's white cells (patches and bare chart paper), refitted
// without the cells beyond four robust sigmas. Both photographs are taken
// with the same camera, so a cell at x in the reference and x' in the
// capture is compared as (capture / F(x')) / (reference / F(x)). With fewer
// than kMinFieldCells cells the field is flat. (Uneven lighting of the chart
// moves with the chart, not the camera: the field absorbs it too, which is
// right for the reference and off by L(x) / L(x') for the capture; a chart
// lit evenly to a few per cent keeps that under the gain's tolerance.)
constexpr int kFieldTerms = 8;
struct FalloffField {
  cv::Point2d centre;
  double scale = 1;
  std::array<double, kFieldTerms> coef{1, 0, 0, 0, 0, 0, 0, 0};
  bool fitted = false;
  static std::array<double, kFieldTerms> Terms(double u, double w) {
    const double r2 = u * u + w * w;
    return {1, u, w, u * u, u * w, w * w, r2 * r2, r2 * r2 * r2};
  }
  double At(const cv::Point2d& p) const {
    const auto t = Terms((p.x - centre.x) / scale, (p.y - centre.y) / scale);
    double f = 0;
    for (int i = 0; i < kFieldTerms; ++i) f += coef[i] * t[i];
    return f;
  }
};
constexpr int kMinFieldCells = 20;

struct LevelSample {
  cv::Point2d at;
  double level = 0;
};

// `terms`: the first that many of FalloffField::Terms (fewer: the vignetting budget term).
FalloffField FitFalloffField(const std::vector<LevelSample>& cells, cv::Size size, int terms = kFieldTerms) {
  FalloffField f;
  f.centre = {(size.width - 1) / 2.0, (size.height - 1) / 2.0};
  f.scale = 0.5 * std::hypot(size.width, size.height);
  const FalloffField flat = f;
  if (static_cast<int>(cells.size()) < kMinFieldCells) return flat;
  std::vector<bool> use(cells.size(), true);
  for (int pass = 0; pass < 3; ++pass) {
    cv::Mat a(0, terms, CV_64F), b(0, 1, CV_64F);
    for (size_t i = 0; i < cells.size(); ++i) {
      if (!use[i]) continue;
      auto t =
          FalloffField::Terms((cells[i].at.x - f.centre.x) / f.scale, (cells[i].at.y - f.centre.y) / f.scale);
      a.push_back(cv::Mat(1, terms, CV_64F, t.data()).clone());
      b.push_back(cells[i].level);
    }
    if (a.rows < kMinFieldCells) return flat;
    cv::Mat sol;
    if (!cv::solve(a, b, sol, cv::DECOMP_SVD)) return flat;
    for (int i = 0; i < terms; ++i) f.coef[i] = sol.at<double>(i);
    std::vector<double> res(cells.size());
    for (size_t i = 0; i < cells.size(); ++i) res[i] = cells[i].level - f.At(cells[i].at);
    const double sigma = std::max(1e-6, RobustSigma(res));
    for (size_t i = 0; i < cells.size(); ++i) use[i] = std::abs(res[i]) <= 4 * sigma;
  }
  f.fitted = f.At(f.centre) > 0;
  return f.fitted ? f : flat;
}

// Robust gains: a cell whose capture / reference ratio is more than five
// robust sigmas (and 1 %: what a falloff field's misfit leaves) from the median in any channel is an
// occluder's or glare's, not the lens's: left out and counted.
std::array<std::vector<std::pair<double, double>>, 3> AgreeingCells(const std::vector<WhiteCell>& cells,
                                                                    int& rejected) {
  std::array<std::vector<double>, 3> ratio;
  for (const WhiteCell& w : cells)
    for (int ch = 0; ch < 3; ++ch) ratio[ch].push_back(w.cap[ch] / w.ref[ch]);
  std::array<double, 3> med{}, sigma{};
  for (int ch = 0; ch < 3; ++ch) med[ch] = Median(ratio[ch]), sigma[ch] = RobustSigma(ratio[ch]);
  std::array<std::vector<std::pair<double, double>>, 3> kept;
  rejected = 0;
  for (size_t i = 0; i < cells.size(); ++i) {
    bool agrees = true;
    for (int ch = 0; ch < 3; ++ch)
      agrees =
          agrees && std::abs(ratio[ch][i] - med[ch]) <= std::max(5 * sigma[ch], 0.01 * std::abs(med[ch]));
    if (!agrees) {
      ++rejected;
      continue;
    }
    for (int ch = 0; ch < 3; ++ch) kept[ch].emplace_back(cells[i].ref[ch], cells[i].cap[ch]);
  }
  return kept;
}

// 0b. The camera's falloff (vignetting): the field fitted to the reference's
// white cells (bare paper and patches, kept a dot's radius from ink), both
// photographs divided by it, so that the dots' contrast and background are
// even over the frame (the centroids' ring median then sees no ramp) and a white cell compares with itself
// wherever the lens moves it.
void FlattenFalloff(Images& im, const ReferenceDots& dots, const DotWindows& w, const CalibrationOptions& opt,
                    LensCalibration& out, int terms = kFieldTerms) {
  std::vector<cv::Rect> rects;
  const int margin = static_cast<int>(std::ceil(w.r_dot)) + 3;
  if (opt.layout && !opt.layout->white_patches.empty())
    rects = LayoutWhiteCells(*opt.layout, dots.layout_to_ref, im.reference.size(), margin);
  for (const cv::Rect& r : PaperWhiteCells(im.ref_gray, w.r_dot, margin)) rects.push_back(r);
  std::vector<LevelSample> samples;
  for (const cv::Rect& r : rects)
    samples.push_back({{r.x + (r.width - 1) / 2.0, r.y + (r.height - 1) / 2.0}, cv::mean(im.ref_gray(r))[0]});
  const FalloffField field = FitFalloffField(samples, im.reference.size(), terms);
  out.falloff_fitted = field.fitted;
  if (!field.fitted) return;
  const double centre = field.At(field.centre);
  cv::Mat f(im.reference.size(), CV_32F);
  for (int y = 0; y < f.rows; ++y)
    for (int x = 0; x < f.cols; ++x)
      f.at<float>(y, x) = static_cast<float>(std::max(0.05, field.At({double(x), double(y)}) / centre));
  out.falloff_corner = std::min(std::min(f.at<float>(0, 0), f.at<float>(0, f.cols - 1)),
                                std::min(f.at<float>(f.rows - 1, 0), f.at<float>(f.rows - 1, f.cols - 1)));
  const bool shared = im.ref_gain_ch[0].data == im.ref_ch[0].data;
  for (cv::Mat* m : {&im.ref_gray, &im.cap_gray}) *m = *m / f;
  for (auto* v : {&im.ref_ch, &im.cap_ch})
    for (cv::Mat& m : *v) m = m / f;
  if (shared) {
    im.ref_gain_ch = im.ref_ch, im.cap_gain_ch = im.cap_ch;
  } else {
    for (auto* v : {&im.ref_gain_ch, &im.cap_gain_ch})
      for (cv::Mat& m : *v) m = m / f;
  }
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

// One channel's gain: capture = gain x reference over the cells, Huber at
// three robust sigmas from the median ratio. Its budget: statistical (the
// cells' robust scatter), quantisation (each image's white, `quant` =
// {reference, capture} relative), JPEG (with jpeg_systematics: `jpeg_rel`,
// each image's from its quantisation tables, relative, where known; else
// half a level at each image's white level / sqrt(3)).
Estimate FitChannelGain(const std::vector<std::pair<double, double>>& cells, bool jpeg_systematics,
                        const std::array<double, 2>& quant,
                        const std::array<std::optional<double>, 2>& jpeg_rel, const ToneCurve& tone,
                        bool& converged) {
  std::vector<double> ratio;
  for (const auto& [r, q] : cells) ratio.push_back(q / r);
  double gain = Median(ratio);
  std::vector<double> res;
  for (const auto& [r, q] : cells) res.push_back(q - gain * r);
  const double s = std::max(1e-6, RobustSigma(res));
  ceres::Problem gp;
  for (const auto& [r, q] : cells)
    gp.AddResidualBlock(ChannelGainResidual::Create(r, q), new ceres::HuberLoss(3 * s), &gain);
  ceres::Solver::Summary summary;
  ceres::Solve(SmallProblemOptions(), &gp, &summary);
  std::vector<std::vector<double>> gsd;
  const bool gcov = BlockStd(gp, {{&gain, 1}}, s, gsd);
  converged = converged && summary.termination_type == ceres::CONVERGENCE && gcov;
  double floor = 0, ref_white = 0;
  for (const auto& cell : cells) ref_white += cell.first;
  ref_white /= cells.size();
  if (jpeg_systematics) {
    const double fixed_ref = HalfLevelRelative(ref_white) / std::sqrt(3.0),
                 fixed_cap = HalfLevelRelative(gain * ref_white) / std::sqrt(3.0);
    floor = gain * std::hypot(jpeg_rel[0].value_or(fixed_ref), jpeg_rel[1].value_or(fixed_cap));
  }
  Estimate e{gain, 0, true};
  e.budget.statistical = gcov ? gsd[0][0] : kNaN;
  e.budget.quantisation = gain * std::hypot(quant[0], quant[1]);
  e.budget.jpeg = floor;
  e.budget.tone_curve = ToneCurveTerm(tone, gain, ref_white);
  e.std = e.budget.Total();
  return e;
}

// The white cells: the layout's patches (when it has them) and the bare
// chart paper around the ink, the paper cells that overlap a patch left out.
std::vector<cv::Rect> WhiteCellRects(const Images& im, const ReferenceDots& dots, const DotWindows& w,
                                     int margin, const CalibrationOptions& opt) {
  std::vector<cv::Rect> rects;
  if (opt.layout && !opt.layout->white_patches.empty())
    rects = LayoutWhiteCells(*opt.layout, dots.layout_to_ref, im.reference.size(), margin);
  const size_t patches = rects.size();
  for (const cv::Rect& r : PaperWhiteCells(im.ref_gray, w.r_dot, margin)) {
    bool overlaps = false;
    for (size_t i = 0; i < patches && !overlaps; ++i) overlaps = (r & rects[i]).area() > 0;
    if (!overlaps) rects.push_back(r);
  }
  return rects;
}

// Step 4: white cells kept clear of ink by more than the blur, the camera's
// falloff field removed, the cells that disagree with the rest left out,
// then a gain per channel.
void FitGain(const Images& im, const ReferenceDots& dots, const DotWindows& w, const Blur& blur,
             const MagnificationFit& fit, const cv::Point2d& c, double axis_rad,
             const CalibrationOptions& opt, LensCalibration& out) {
  const int margin =
      static_cast<int>(std::ceil(1.5 * blur.capture_px / std::max(0.5, blur.sv[1]) + blur.reference_px + 3));
  const std::vector<cv::Rect> rects = WhiteCellRects(im, dots, w, margin, opt);
  const std::vector<WhiteCell> cells = WhiteCellMeans(rects, im, fit, c, axis_rad);
  const auto kept = AgreeingCells(cells, out.white_cells_rejected);
  out.white_cells = static_cast<int>(kept[0].size());
  constexpr int kMinCells = 5;
  if (out.white_cells_rejected > 0)
    out.warnings.push_back(
        std::to_string(out.white_cells_rejected) + " of " + std::to_string(cells.size()) +
        " white cells disagree with the rest (an occluder, glare or a shadow?): left out of the gain");
  if (out.white_cells < kMinCells || out.white_cells < 0.5 * cells.size()) {
    out.warnings.push_back("too few white cells agree (" + std::to_string(out.white_cells) + " of " +
                           std::to_string(cells.size()) + "): the gain is not observable");
    for (auto& g : out.gain) g = {kNaN, kNaN, false};
    return;
  }
  std::vector<cv::Rect> cap_rects;
  for (const WhiteCell& cell : cells)
    cap_rects.emplace_back(static_cast<int>(std::lround(cell.at_cap.x)) - kCell / 2,
                           static_cast<int>(std::lround(cell.at_cap.y)) - kCell / 2, kCell, kCell);
  const std::array<double, 3> q_ref = QuantisationRelative(im.ref_input, rects),
                              q_cap = QuantisationRelative(im.cap_input, cap_rects);
  std::array<std::optional<std::array<double, 3>>, 2> jpeg_rel;
  for (int i = 0; i < 2; ++i)
    if (opt.jpeg_quantisation[i])
      jpeg_rel[i] = JpegWhiteRelative(i == 0 ? im.ref_input : im.cap_input, i == 0 ? rects : cap_rects,
                                      *opt.jpeg_quantisation[i], im.tone);
  for (int ch = 0; ch < 3; ++ch) {
    std::array<std::optional<double>, 2> rel;
    for (int i = 0; i < 2; ++i)
      if (jpeg_rel[i]) rel[i] = (*jpeg_rel[i])[ch];
    out.gain[ch] =
        FitChannelGain(kept[ch], opt.jpeg_systematics, {q_ref[ch], q_cap[ch]}, rel, im.tone, out.converged);
  }
}

// A white-balance change between the shots multiplies each channel as the
// lens's transmission does, so the gain carries it; what gives it away is
// colour: a clear lens is grey within max_lens_colour_change, a white
// balance (auto, or another preset) moves red / green or blue / green by
// several per cent. Beyond that and 3 standard errors: warned of, reported.
void CheckGainColour(const CalibrationOptions& opt, LensCalibration& out) {
  if (!out.gain[1].observable) return;
  const Estimate& g = out.gain[1];
  for (int ch : {0, 2}) {
    const Estimate& c = out.gain[ch];
    const double ratio = c.value / g.value, sd = ratio * std::hypot(c.std / c.value, g.std / g.value);
    if (std::abs(ratio - 1) <= opt.max_lens_colour_change + 3 * sd) continue;
    out.white_balance_change_suspected = true;
    out.warnings.push_back(std::string(ch == 0 ? "red" : "blue") + " / green of the gains is " + Fmt(ratio) +
                           " (+- " + Fmt(sd, 2) + "), more coloured than a clear lens (within " +
                           Fmt(100 * opt.max_lens_colour_change, 2) +
                           " %): a white-balance change between the shots (or a tinted lens)? The gains "
                           "include it; lock the white balance");
    return;
  }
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

}  // namespace

double ErrorBudget::Total() const {
  return std::sqrt(statistical * statistical + camera_scale * camera_scale + distortion * distortion +
                   vignetting * vignetting + quantisation * quantisation + jpeg * jpeg +
                   tone_curve * tone_curve + exposure * exposure + tilt * tilt);
}

LensCalibration CalibrateCapture(const cv::Mat& reference_in, const cv::Mat& capture_in,
                                 const TrialLens& nominal_lens, const CalibrationOptions& opt) {
  RequireInputs(reference_in, capture_in, nominal_lens);
  const TrialLens lens = detail::FittedLens(nominal_lens, opt);  // tilted when given
  LensCalibration out;
  out.lens = lens, out.nominal_lens = nominal_lens;
  Images im = PrepareImages(reference_in, capture_in, opt, out);  // 0. JPEG colour rounding undone
  out.center_px =
      opt.center_px.value_or(cv::Point2d((im.capture.cols - 1) / 2.0, (im.capture.rows - 1) / 2.0));
  Require(InsideWithMargin(out.center_px, im.capture.size(), 0),
          "calibration: the optical centre must lie in the image");
  const cv::Point2d c = out.center_px;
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
  CheckBlur(blur, lens, FocalLength(opt, dots, im.reference.size()), opt, out);
  std::vector<DotPair> pairs = ChannelCentroids(im, dots, matches, blur, opt.min_matched, out);

  const double focal_px = FocalLength(opt, dots, im.reference.size());
  const MagnificationFit fit = FitMagnification(pairs, matches.affine, c, axis_rad, power,
                                                im.reference.size(), focal_px, opt, out);  // 2.
  detail::CheckAxis(opt, out);
  detail::VertexStep(opt, out);                                  // 3.
  FitGain(im, dots, windows, blur, fit, c, axis_rad, opt, out);  // 4.
  if (out.falloff_fitted) VignettingTerm(unflattened, dots, windows, matches, blur, focal_px, opt, out);
  detail::ApplyExposure(opt, out);
  detail::CheckGains(opt, out);
  CheckGainColour(opt, out);
  if (!out.converged)
    out.warnings.push_back("a solve did not converge or a covariance failed: treat the values with care");
  out.corrections = FittedCorrections(out);  // 5.
  return out;
}

cv::Matx23d LensCalibration::Geometry(int channel) const {
  const cv::Matx23d lens_map =
      MagnificationMap(magnification[channel][0].value, magnification[channel][1].value,
                       lens.axis_deg + axis_offset_deg.value, center_px);
  // x_cap = c + A (R (x - c) + t) = lens_map(c + R (x - c) + t).
  const double th = rotation_deg.value * kDeg, ct = std::cos(th), st = std::sin(th);
  const cv::Matx33d pose(ct, st, center_px.x - ct * center_px.x - st * center_px.y + translation_px[0].value,
                         -st, ct, center_px.y + st * center_px.x - ct * center_px.y + translation_px[1].value,
                         0, 0, 1);
  const cv::Matx33d l(lens_map(0, 0), lens_map(0, 1), lens_map(0, 2), lens_map(1, 0), lens_map(1, 1),
                      lens_map(1, 2), 0, 0, 1);
  const cv::Matx33d g = l * pose;
  return {g(0, 0), g(0, 1), g(0, 2), g(1, 0), g(1, 1), g(1, 2)};
}

}  // namespace lgtsim::calibration
