// The calibration's problems, solves and report, shared by its source files
// (the data they work on: measurements.h). Step 2 magnification_fit.cpp,
// step 3 vertex_fit.cpp, step 4 gain_fit.cpp, the Solver::Options and the
// covariance solver.cpp, the budget's systematic terms error_budget.cpp, the
// checks that warn capture_checks.cpp. Internal to lgtsim_calibration.
#pragma once
#include <ceres/ceres.h>

#include <limits>
#include <numbers>
#include <string>
#include <utility>
#include <vector>

#include "calibration/lens_calibration.h"
#include "calibration/measurements.h"
#include "calibration/residuals.h"

namespace lgtsim::calibration::detail {

inline constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
inline constexpr double kDeg = std::numbers::pi / 180.0;
// No trial lens sits closer to the camera's pupil than this (its mount).
inline constexpr double kMinVertexM = 0.005;

// `v` with `digits` significant digits, for messages.
std::string Fmt(double v, int digits = 4);

// The chi-square distribution's 99.9 % point for k degrees of freedom
// (Wilson-Hilferty; within 1 % of the exact value from k = 1 up).
double ChiSquareQuantile999(int k);

// Standard deviations of the blocks' entries from ceres::Covariance, times `scale`.
bool BlockStd(ceres::Problem& problem, const std::vector<std::pair<double*, int>>& blocks, double scale,
              std::vector<std::vector<double>>& out);

// The one Solver::Options of every calibration problem: dense QR (a few to
// a few dozen parameters), tolerances far below the standard errors.
ceres::Solver::Options SolverOptions();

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

// Step 2 (magnification_fit.cpp): where the fitted model puts reference
// pixel (x, y) of channel `ch` in the capture, both as photographed.
cv::Point2d MapToCapture(const MagnificationFit& fit, const cv::Point2d& c, double axis_rad, int ch, double x,
                         double y);
// Step 2: the fit (refused when its rms residual shows another chart), its
// values and standard errors into `out`.
MagnificationFit FitMagnification(std::vector<DotPair>& pairs, const cv::Matx23d& affine,
                                  const cv::Point2d& c, double axis_rad, const std::array<double, 2>& power,
                                  cv::Size size, double focal_px, const CalibrationOptions& opt,
                                  LensCalibration& out);

// Step 3: M_c = 1 / (1 - v P_c (1 - v / d)) per channel and observable
// meridian, from out.magnification, for the lens `lens`; fills
// out.vertex_distance_m, camera_scale, refractive_index, channel_power_D,
// meridian_observable, dispersion_resolved and its warnings.
void FitVertexAndDispersion(const TrialLens& lens, const CalibrationOptions& opt, LensCalibration& out);

// Step 4 (gain_fit.cpp): a gain per channel from the white cells.
void FitGain(const Images& im, const ReferenceDots& dots, const DotWindows& w, const Blur& blur,
             const MagnificationFit& fit, const cv::Point2d& c, double axis_rad,
             const CalibrationOptions& opt, LensCalibration& out);

// The budget's systematic terms (error_budget.cpp; ErrorBudget).
// The magnifications' JPEG floors [channel][meridian].
std::array<std::array<double, 2>, 3> JpegMagnificationFloor(const MagnificationFit& fit,
                                                            const std::array<double, 2>& power, size_t dots,
                                                            double distance_m, const CalibrationOptions& opt);
// A camera model's k1 tolerance carried to a magnification m.
double CameraModelDistortionTerm(double m, const std::vector<DotPair>& pairs, const CameraOptics& cam,
                                 double tol);
// The step wedge's tone curve's share of a gain.
double ToneCurveTerm(const ToneCurve& t, double gain, double ref_white_linear);
// Half an 8-bit sRGB level at linear level l, relative to l.
double HalfLevelRelative(double l);
// 8-bit quantisation of one image's white, relative, per channel (0: not 8-bit data).
std::array<double, 3> QuantisationRelative(const cv::Mat& linear, const std::vector<cv::Rect>& rects);
// JPEG's flat-area error at one image's white from its quantisation tables, relative, per channel.
std::array<double, 3> JpegWhiteRelative(const cv::Mat& linear, const std::vector<cv::Rect>& rects,
                                        const JpegQuantisation& quantisation, const ToneCurve& tone);
// Steps 1d-4 again with the falloff field short of its last term: each
// estimate's change is its vignetting term.
void VignettingTerm(const Images& raw, const ReferenceDots& dots, const DotWindows& w, const Matches& m,
                    const Blur& b, double focal_px, const CalibrationOptions& opt, LensCalibration& out);

// capture_checks.cpp. Step 1e: the measured blur against the nominal lens's defocus.
void CheckBlur(const Blur& b, const TrialLens& lens, double focal_px, const CalibrationOptions& opt,
               LensCalibration& out);
// After step 4: gains more coloured than a clear lens (a white-balance change).
void CheckGainColour(const CalibrationOptions& opt, LensCalibration& out);
// The lens the fit uses: the nominal one, tilted when
// CalibrationOptions::tilt is given.
TrialLens FittedLens(const TrialLens& nominal, const CalibrationOptions& opt);
// Step 3 with the tilt (in place of FitVertexAndDispersion): a sphere's
// tilt measured from its meridians first (fitted with it where --tilt says
// the lens is tilted; warned of beyond 3 standard errors where not); then
// step 3 and the tilt's budget term of v and the indices (a sphere: the
// measured tilt's; a cylinder: the given tilt's tolerance, or the stated
// tolerance with a note).
void VertexStep(const CalibrationOptions& opt, LensCalibration& out);
// After step 2: the fitted cylinder axis against the nominal one.
void CheckAxis(const CalibrationOptions& opt, LensCalibration& out);
// After step 4: the gains divided by the exposure ratio (given, from the
// metadata, else 1), with its tolerance as a budget term ...
void ApplyExposure(const CalibrationOptions& opt, LensCalibration& out);
// ... then the tone-curve term without a wedge, and the gains' physics: a
// gain above 1 refused, one below a clear lens's warned of.
void CheckGains(const CalibrationOptions& opt, LensCalibration& out);

}  // namespace lgtsim::calibration::detail
