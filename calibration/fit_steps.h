// The calibration's steps and helpers shared by its source files:
// lens_calibration.cpp runs the steps (CalibrateCapture), vertex_fit.cpp
// holds step 3 (the vertex distance and the dispersion from the fitted
// magnifications), capture_checks.cpp the checks of what the photographs
// alone cannot show (exposure, tone curve, axis, tilt, camera scale).
// Internal to lgtsim_calibration: not part of its public interface.
#pragma once
#include <ceres/ceres.h>

#include <limits>
#include <numbers>
#include <string>
#include <utility>
#include <vector>

#include "calibration/lens_calibration.h"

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

// Dense, tight tolerances: the calibration's small problems.
ceres::Solver::Options SmallProblemOptions();

// Step 3: M_c = 1 / (1 - v P_c (1 - v / d)) per channel and observable
// meridian, from out.magnification, for the lens `lens`; fills
// out.vertex_distance_m, camera_scale, refractive_index, channel_power_D,
// meridian_observable, dispersion_resolved and its warnings.
void FitVertexAndDispersion(const TrialLens& lens, const CalibrationOptions& opt, LensCalibration& out);

// capture_checks.cpp. The lens the fit uses: the nominal one, tilted when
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
