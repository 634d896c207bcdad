// Calibration of a trial lens from two photographs of an eye chart, the
// reference (no lens) and the capture (through it): the three corrections the
// paper's appendix A takes from nominal values, fitted. They are the lens's
// anisotropic magnification (hence its vertex distance v), its transmission
// (a gain per channel) and its dispersion (an index per channel).
//
// The model (residuals.h's LensMagnificationResidual, the one place it is
// written), in the capture's pixels about the optical centre c:
//   x_cap = c + A (R(theta) (x_ref - c) + t),  A = M_axis u u^T + M_perp w w^T,
// the chart's pose (theta, t) a nuisance, (M_axis, M_perp) per channel along
// and across the lens's axis phi + dphi (dphi its mounting error, under a
// prior). Then M_c = s / (1 - v P_c (1 - v / d)) per channel and meridian
// (eq. 5 at the chart's distance d, P_c the chromatic power, s the camera's
// scale change: fitted for a cylinder, a stated prior for a sphere).
//
// The program follows Ceres' examples/bundle_adjuster.cc: the data
// (measurements.h: images, fiducials, white cells), the residuals
// (residuals.h), the problems built and solved (magnification_fit.cpp,
// vertex_fit.cpp, gain_fit.cpp, solver.cpp), and the report: the standard
// errors' budget (error_budget.cpp), the warnings (capture_checks.cpp) and
// the JSON (calibration_json.cpp). docs/model-choices.md says why each
// piece is as it is; docs/validation.md what the nuisance tests measured.
//
// CalibrateCapture refuses (lgtsim::Error) rather than return a
// converged-looking answer: images of different sizes or not CV_32FC3, no
// fiducials or too few matched, an rms residual over max_rms_px (another
// chart), a fitted v under 5 mm (no lens), a gain above 1 beyond 3 SE, or
// with strict_blur a blur the nominal lens cannot give. What it can only
// suspect it warns of (LensCalibration::warnings).
#pragma once
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include <array>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "calibration/camera_optics.h"
#include "calibration/capture_inputs.h"
#include "calibration/fiducials.h"
#include "calibration/jpeg_colour.h"
#include "core/spectacle_lens.h"
#include "validate/chart.h"
#include "validate/corrections.h"

namespace lgtsim::calibration {

struct CalibrationOptions {
  std::optional<cv::Point2d> center_px;  // optical centre; default the image centre
  std::optional<ChartLayout>
      layout;  // validate/chart.h, what `lgtsim chart` writes: fiducials, white patches
  // The chart's distance from the camera's pupil (m), in the magnification
  // 1 / (1 - v P (1 - v / d)) (core/spectacle_lens.h); default the layout's
  // distance_m, else infinity (eq. 5, with a warning: v then comes out
  // short by about v^2 / d).
  std::optional<double> chart_distance_m;
  // The camera's own optics (camera_optics.h): both photographs undistorted
  // with them, k1 known within camera_k1_tolerance. Without them step 2 fits
  // residuals.h's RadialUndistortion (fit_distortion) under distortion_prior.
  std::optional<CameraOptics> camera;
  double camera_k1_tolerance = 0.002;
  bool fit_distortion = true;
  double distortion_prior = 0.2;
  // The camera's scale change between the shots: fitted where the meridians'
  // powers differ by min_scale_power_difference_D (a cylinder), else 1 within
  // camera_scale_tolerance (a tripod with focus and zoom locked), which gives
  // a sphere's v as an interval (LensCalibration::vertex_interval_m).
  double camera_scale_tolerance = 5e-4;
  double min_scale_power_difference_D = 0.25;
  double axis_prior_deg = 3.0;        // sigma of the lens' mounting error dphi
  double min_power_D = 0.1;           // |P| below this: the meridian says nothing on v
  int min_matched = 8;                // fewer fiducials than this: refuse (the 10-parameter model)
  double min_matched_fraction = 0.5;  // of the reference fiducials expected in the frame
  double max_rms_px = 1.0;            // a worse fit is not this chart: refuse
  // The check of the measured blur against the nominal lens's defocus: the
  // focal length in the images' pixels (default the layout's) and the
  // aperture diameter give the expected blur; a blur off by more than
  // blur_tolerance of it (and its standard error) is warned of, or refused
  // with strict_blur.
  std::optional<double> focal_px;
  double camera_pupil_mm = 4.0;
  double blur_tolerance = 0.2;
  bool strict_blur = false;
  // The inputs went through 8-bit JPEG: the codec's systematic errors, which
  // the residuals cannot show, enter the standard errors (ErrorBudget::jpeg:
  // jpeg_magnification_sigma on every magnification, a fraction
  // jpeg_chroma_lateral_fraction / sqrt(dots) of the lateral colour on red's
  // and blue's; the gains' from jpeg_quantisation).
  bool jpeg_systematics = true;
  // With jpeg_systematics: undo the decoder's rounded colour conversion
  // (jpeg_colour.h) before the centroids; off for ReadJpegExactColour's images.
  bool undo_jpeg_colour = true;
  // The reference's and the capture's JPEG tables (jpeg_colour.h), for the
  // gains' JPEG term; unknown: half a level of each shot's white / sqrt(3).
  std::array<std::optional<JpegQuantisation>, 2> jpeg_quantisation;
  double jpeg_magnification_sigma = 5e-5;
  // A clear lens is grey within this (the paper's transmissions differ by
  // 2.2 % red to blue): gains more coloured, beyond 3 SE, are warned of as a
  // white-balance change between the shots.
  double max_lens_colour_change = 0.025;
  double jpeg_chroma_lateral_fraction = 1.0;
  // The capture's light over the reference's (t / N^2 x ISO): given, else
  // from both files' metadata, else 1; the gains are divided by it, with
  // exposure_tolerance as a budget term. Unknown exposure and a gain below
  // min_clear_transmission: warned of.
  std::optional<double> exposure_ratio;
  std::array<std::optional<ExposureSettings>, 2> exposure;
  double exposure_tolerance = 0;
  double min_clear_transmission = 0.88;
  // Linear light (RAW, linear TIFF): no tone curve. Else, without a step
  // wedge, sRGB's is assumed and the gains carry tone_slope_tolerance of its
  // log-log slope as a term, with a warning.
  bool linear_input = false;
  double tone_slope_tolerance = 0.2;
  // The lens's tilt: given, the fit uses TiltedLens's powers within
  // given_tilt_tolerance_deg; not given, a sphere's is measured from its
  // meridians (warned of beyond 3 SE) and a cylinder's v carries
  // tilt_tolerance_deg about the worst axis.
  std::optional<LensTilt> tilt;
  double given_tilt_tolerance_deg = 1.0;
  double tilt_tolerance_deg = 3.0;
  // A gain's JPEG term above this (relative; low quality, subsampled chroma): warned of.
  double max_gain_jpeg_term = 0.002;
  // The fitted cylinder axis more than max(3 standard errors, this) from the nominal one: warned of.
  double max_axis_offset_deg = 5.0;
};

// A reported standard error's parts, in the quantity's own units; the
// standard error is their root sum of squares (docs/model-choices.md,
// "The standard errors' budget", says how each is computed):
//   statistical   the residuals' scatter through ceres::Covariance (the
//                 fitted distortion held fixed);
//   camera_scale  the stated camera-scale tolerance (a sphere's v);
//   distortion    the fitted distortion's share (no camera model), or the
//                 camera model's stated k1 tolerance (camera_k1_tolerance);
//   vignetting    the change when the falloff field loses its highest term;
//   quantisation  8-bit levels that the noise does not dither (gains);
//   jpeg          the codec's systematic floors (jpeg_systematics; the
//                 gains' from the files' quantisation tables when known);
//   tone_curve    the step wedge's tone curve's covariance (gains); without
//                 a wedge on 8-bit input, the assumed sRGB curve's slope
//                 tolerance (tone_slope_tolerance);
//   exposure      the exposure ratio's stated tolerance (gains);
//   tilt          the lens's tilt: a sphere's measured one (the change of v
//                 a tilt of the data's standard error makes, or the
//                 detected tilt's whole effect), a given tilt's
//                 tolerance (v, indices).
// A sphere's camera-scale ambiguity and a cylinder's unmeasurable tilt are
// not in the standard errors: bounds on what the photographs cannot show,
// not random errors, they are stated beside them
// (LensCalibration::vertex_interval_m, index_scale_halfwidth, tilt_halfwidth).
struct ErrorBudget {
  double statistical = 0, camera_scale = 0, distortion = 0, vignetting = 0, quantisation = 0, jpeg = 0;
  double tone_curve = 0, exposure = 0, tilt = 0;
  double Total() const;
};

// One fitted quantity with its standard error; NaN value when not observable.
// Where `budget` is filled (magnifications, v, indices, gains), std is its Total().
struct Estimate {
  double value = 0, std = 0;
  bool observable = true;
  ErrorBudget budget{};
};

struct LensCalibration {
  TrialLens lens;
  cv::Point2d center_px;
  double chart_distance_m = 0;  // used in the magnification (infinity: eq. 5)
  // Step 2: magnifications [channel][0 = axis, 1 = perp], RGB order, along
  // and across fit_axis_deg + axis_offset_deg (fit_axis_deg: the lens's axis
  // when step 2 ran; a sphere's measured tilt may turn `lens` afterwards).
  double fit_axis_deg = 0;
  std::array<std::array<Estimate, 2>, 3> magnification;
  Estimate axis_offset_deg, rotation_deg;  // dphi, theta (counter-clockwise as displayed)
  std::array<Estimate, 2> translation_px;
  // Step 3.
  Estimate vertex_distance_m;
  Estimate camera_scale{1, 0, false};
  // A sphere (camera scale not fitted): v for a camera scale of 1 -+ the
  // stated tolerance, the range the scale prior allows (NaN: scale fitted).
  std::array<double, 2> vertex_interval_m{std::numeric_limits<double>::quiet_NaN(),
                                          std::numeric_limits<double>::quiet_NaN()};
  // ... and how far the red and blue indices move with v over that range
  // (RGB order, green 0; 0 where the scale is fitted).
  std::array<double, 3> index_scale_halfwidth{};
  // The lens as fitted (the nominal one, tilted when CalibrationOptions::tilt
  // is given) is `lens`; the nominal one as given:
  TrialLens nominal_lens;
  // A sphere's tilt as its meridians' magnifications show it (tan^2 t, signed:
  // + about the axis meridian, - across it; observable: a sphere without a
  // given tilt), and the tilt in degrees and its axis that follow.
  Estimate tilt_tan2{0, 0, false};
  double tilt_deg = 0, tilt_axis_deg = 0;
  bool tilt_suspected = false;  // beyond 3 standard errors: warned of
  // A cylinder without a given tilt: how far a tilt of up to
  // CalibrationOptions::tilt_tolerance_deg (about the worst axis) moves v (m)
  // and the red and blue indices, stated beside their standard errors.
  std::array<double, 3> tilt_halfwidth{};  // v, mu_r, mu_b
  // The exposure ratio the gains were divided by and where it came from:
  // "given", "metadata", or "assumed" (1: unknown).
  double exposure_ratio = 1;
  std::string exposure_source = "assumed";
  bool axis_offset_suspected = false;  // the fitted cylinder axis off the nominal: warned of
  // Step 2 without a camera model: kappa1 and kappa2 of residuals.h's
  // RadialUndistortion (observable: fitted), and OpenCV's k1 and k2 they
  // amount to (NaN when the focal length is not known).
  Estimate distortion{0, 0, false}, distortion_kappa2{0, 0, false};
  double distortion_k1 = 0, distortion_k2 = 0;
  std::array<bool, 2> meridian_observable{};  // |P| >= min_power_D along axis, perp
  std::array<Estimate, 3> refractive_index;   // green fixed at kLensIndexYellow (std 0)
  bool dispersion_resolved = false;           // mu_b - mu_r > 3 standard errors: lateral colour seen
  std::array<std::array<double, 2>, 3> channel_power_D{};  // P (mu_c - 1)/(mu_y - 1), NaN if unknown
  // Step 4.
  std::array<Estimate, 3> gain;
  // Diagnostics.
  int fiducials_reference = 0, fiducials_matched = 0, white_cells = 0;
  int white_cells_rejected = 0;  // step 4: cells whose ratio disagrees with the rest (occlusion, glare)
  int fiducials_occluded = 0;    // step 1: dots whose background ring is not paper, left out
  int fiducials_lost = 0;        // step 1: dots expected in the capture but not used (occluded or not found)
  bool falloff_fitted = false;   // step 4: the vignetting field was fitted (else flat)
  // Step 4: the gains' colour, red / green and blue / green, off a clear
  // lens's by more than CalibrationOptions::max_lens_colour_change and 3
  // standard errors: a white-balance change between the shots (or a tinted
  // lens; the data cannot tell which), warned of.
  bool white_balance_change_suspected = false;
  // Step 0c: the camera's tone curve from the layout's step wedge (grey_steps):
  // linear light u = exp(g1 log d + g2 (log d)^2) of the images' values d
  // decoded as sRGB (sRGB data: 1, 0); rms of the steps' log residuals.
  bool tone_curve_fitted = false;
  std::array<double, 2> tone_curve{1, 0};
  double tone_curve_rms = 0;
  double falloff_corner = 1;   // the field at the darker corner over the centre
  double rms_residual_px = 0;  // step 2, over all dots and channels
  double blur_px = 0;          // capture blur radius estimated from the dots' second moments
  // Step 1e: the blur the nominal lens should give (NaN: not checked) and
  // whether the measured one agrees with it.
  double blur_expected_px = std::numeric_limits<double>::quiet_NaN(), blur_std_px = 0;
  bool blur_agrees = true;
  // Fractions of the reference's and the capture's pixels whose JPEG colour
  // rounding was undone (0, 0 when it was not: no JPEG, or not libjpeg's).
  std::array<double, 2> jpeg_colour_undone{};
  // The JPEG DC steps (luma, chroma) of the reference's and the capture's
  // tables, from CalibrationOptions::jpeg_quantisation (0: not known).
  std::array<std::array<int, 2>, 2> jpeg_dc_steps{};
  bool undistorted = false;  // step 0: both photographs undistorted with CalibrationOptions::camera
  bool converged = false;    // every solve converged and every covariance was computed
  std::vector<std::string> warnings;
  // Step 5: what Table 2 applies (validate/corrections.h): green's fitted
  // geometry, the gain (1 where not observable), the axis with its fitted
  // offset, effective powers S M with the fitted green magnification, per
  // channel with the fitted indices (and each channel's own map: lateral
  // colour) where the dispersion was resolved, else the paper's indices.
  Corrections corrections;

  // Green channel's magnification: the one that goes with the nominal power.
  std::array<double, 2> Magnification() const {
    return {magnification[1][0].value, magnification[1][1].value};
  }
  // The fitted map reference pixel -> capture pixel of one channel (2x3).
  cv::Matx23d Geometry(int channel = 1) const;
};

// Fits the lens from a reference and a capture (CV_32FC3 linear RGB, same
// size). `lens` is the nominal lens (core/spectacle_lens.h): its powers and
// axis are taken as known, its vertex distance only starts the coarse
// alignment and the vertex fit. Throws lgtsim::Error as listed at the top of
// this header.
LensCalibration CalibrateCapture(const cv::Mat& reference, const cv::Mat& capture, const TrialLens& lens,
                                 const CalibrationOptions& options = {});

// The JSON that `lgtsim calibrate` writes (non-observable values are null),
// with CorrectionsToJson(corrections) under "corrections".
nlohmann::json ToJson(const LensCalibration& c);

}  // namespace lgtsim::calibration
