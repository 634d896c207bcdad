// Calibration of a trial lens from two photographs of an eye chart: the
// reference (no lens) and the capture (through the lens). It fits the three
// corrections of the paper's appendix A that the paper takes from nominal
// values: the lens' anisotropic magnification (hence its vertex distance v),
// its transmission (a gain per colour channel) and its dispersion (a
// refractive index per channel, hence a power per channel).
//
// The model, in the capture's pixels (x right, y down, pixel centres at
// integers) about the optical centre c (default: the image centre):
//   x_cap = c + A (R(theta) (x_ref - c) + t),
//   A = M_axis u u^T + M_perp w w^T,  u = (cos phi', -sin phi'), w = (sin phi', cos phi'),
// i.e. the chart may move (t) and turn (theta) between the two photographs
// (nuisance), then the lens, fixed to the camera, magnifies by M_axis along
// its axis phi' = phi + dphi and by M_perp across it (phi counter-clockwise
// from the horizontal as displayed, as in optics-model.md; dphi, the lens'
// mounting error, has a prior of a few degrees so that an isotropic lens,
// which cannot tell it, still has a covariance). Each colour channel has its
// own (M_axis, M_perp): that is the lateral colour of a dispersive lens.
// A change of the camera's scale between the photographs (refocusing, zoom
// creep, the camera moved) multiplies every M by s: step 3 fits s where the
// meridians' powers differ (a cylinder) and otherwise takes s = 1 within a
// stated tolerance (CalibrationOptions::camera_scale_tolerance), which then
// enters v's standard error.
//
// The steps (CalibrateCapture):
//  0. the camera's distortion undone with an OpenCV camera model when given
//     (camera_optics.h); 0c. (after the reference's dots are found) the
//     camera's tone curve fitted to the layout's grey step wedge and both
//     shots mapped to linear light by it (FitToneCurve); 0b. the camera's
//     falloff (vignetting): a smooth field fitted to the reference's white
//     cells, divided out of both shots (FlattenFalloff);
//  0. JPEG inputs (CalibrationOptions::jpeg_systematics): the decoder's
//     rounded colour conversion is undone (calibration/jpeg_colour.h) for the
//     fiducial steps, which would otherwise see red's colour fringes shrunk
//     and blue's stretched (images from ReadJpegExactColour, the chroma
//     decoded as YCbCr, need none: undo_jpeg_colour off);
//  1. fiducials: dark dots are found in the reference (or taken from the
//     chart layout and refined there), the capture is coarsely aligned to the
//     reference (ECC affine on reduced images, started from the nominal
//     lens), each dot is looked for near its predicted place in the capture,
//     and both are centroided per channel to sub-pixel accuracy (fiducials.h);
//  2. magnification: a Ceres problem, one LensMagnificationResidual (px) per
//     dot and channel, Huber loss at three robust sigmas, a prior on dphi;
//     without a camera model, the camera's radial distortion kappa1, kappa2 too
//     (residuals.h's RadialUndistortion, about the image centre);
//  3. vertex distance and dispersion: a second Ceres problem, one
//     VertexMagnificationResidual per channel and observable meridian,
//     M_c = 1 / (1 - v P_c (1 - v / d)), P_c = P (mu_c - 1) / (mu_y - 1)
//     (eq. 5 for a chart at distance d, core/spectacle_lens.h, with the
//     chromatic power of appendix A), unknowns v, mu_r and mu_b. Green is the reference
//     wavelength (mu_g = mu_y = 1.5085, the paper's values), which fixes the
//     otherwise free scale between v and (mu - 1). A meridian with |P| below
//     CalibrationOptions::min_power_D carries no information on v: it is left
//     out and flagged; with no observable meridian v and the indices are not
//     reported (NaN) and a warning says so;
//  4. gain: a third problem, one ChannelGainResidual per white cell (a block
//     of pixels of a white patch, or of bare paper when no layout is given,
//     kept clear of ink by more than the capture's blur), capture = gain x
//     reference at the place the fitted model maps it to, Huber loss.
//  5. corrections: what Table 2 applies (validate/corrections.h), from the
//     fit (LensCalibration::corrections).
// Each step is a function of lens_calibration.cpp (PrepareImages,
// FindReferenceDots, MatchInCapture, EstimateBlur, ChannelCentroids,
// FitMagnification, FitVertexAndDispersion, FitGain, FittedCorrections);
// CalibrateCapture runs them in this order.
// Standard errors: each reported one (magnifications, v, indices, gains) is
// the root sum of squares of a budget (ErrorBudget, in Estimate::budget):
// the statistical part from ceres::Covariance, scaled by the robust (MAD)
// estimate of the residuals' sigma (step 3 propagates step 2's and is
// inflated by its own reduced chi-square when that exceeds 1), and the
// systematic terms: the camera-scale tolerance, the camera's distortion, the
// vignetting field's truncation, 8-bit quantisation and JPEG's floors
// (CalibrationOptions::jpeg_systematics). A term common to every channel
// (the distortion's share, JPEG's luma floor, vignetting) is carried to v
// whole, not averaged over the channels.
//
// Sanity checks (warnings, in LensCalibration::warnings): the measured blur
// against the nominal lens's defocus (step 1e; refused with strict_blur),
// dots whose background ring is not paper (refused, counted), white cells
// that disagree with the rest (left out; too few agreeing: no gain), the
// channels' disagreement beyond the chi-square's 0.1 % tail, a sphere's
// camera-scale ambiguity, an unknown chart distance, gains too coloured for
// a clear lens (a white-balance change between the shots).
//
// Refusals (lgtsim::Error, never a converged-looking answer): images of
// different sizes or not CV_32FC3, no fiducials in the reference, fewer than
// min_matched fiducials (or under min_matched_fraction of those expected in
// the frame) found in the capture, a fit whose rms residual exceeds
// max_rms_px (a capture of another chart), a fitted v under 5 mm (no lens:
// the reference given twice), or, with strict_blur, a blur the nominal lens
// cannot give.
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
  // The camera's own optics (camera_optics.h: cv::calibrateCamera's K and
  // distortion coefficients): both photographs are undistorted with them
  // first (step 0), and the model's k1 is taken as known within
  // camera_k1_tolerance (a budget term). Without a model, step 2 fits a
  // radial distortion kappa1 rho^2 + kappa2 rho^4 about the image centre
  // (fit_distortion; a magnified dot at r moves by kappa1 (M^2 - 1) r^3 / R^2
  // + kappa2 (M^4 - 1) r^5 / R^4, which the dots' spread in r tells from M,
  // the covariance saying how well), with a weak prior distortion_prior on each.
  std::optional<CameraOptics> camera;
  double camera_k1_tolerance = 0.002;
  bool fit_distortion = true;
  double distortion_prior = 0.2;
  // Camera motion between the shots (step 3): the rotation and shift are
  // fitted always (step 2's pose); the scale s where the lens's meridians
  // differ in power by at least min_scale_power_difference_D (a cylinder),
  // else s = 1 +- camera_scale_tolerance (a prior, which enters v's
  // standard error: about tolerance / (|P| M), 0.2 mm at 2.25 D), with a
  // warning. 0.05 %: the scale change of a camera left on a tripod with
  // focus and zoom locked (a 7 m chart moved 3.5 mm, or focus breathing of
  // a locked lens); refocusing or zoom creep give 0.1-1 %.
  double camera_scale_tolerance = 5e-4;
  double min_scale_power_difference_D = 0.25;
  double axis_prior_deg = 3.0;        // sigma of the lens' mounting error dphi
  double min_power_D = 0.1;           // |P| below this: the meridian says nothing on v
  int min_matched = 8;                // fewer fiducials than this: refuse (the 10-parameter model)
  double min_matched_fraction = 0.5;  // of the reference fiducials expected in the frame
  double max_rms_px = 1.0;            // a worse fit is not this chart: refuse
  // Sanity check of the nominal lens (step 1e): the camera's focal length in
  // the images' pixels (default the layout's focal_px, scaled to the
  // reference) and aperture diameter (focal length / f-number; default the
  // paper's camera, 20 mm at f/5), which give the defocus blur the nominal
  // lens should show; a measured blur further off than 3 of its standard
  // errors + blur_tolerance of the expectation + 0.5 px is warned of, or
  // refused with strict_blur.
  std::optional<double> focal_px;
  double camera_pupil_mm = 4.0;
  double blur_tolerance = 0.2;
  bool strict_blur = false;
  // The inputs went through 8-bit JPEG (photographs, modelled captures): add
  // the codec's systematic errors, which no amount of averaging removes and
  // the residuals cannot show, to the standard errors. JPEG's colour
  // conversion and 4:2:0 chroma coding shift a uniform colour by up to about
  // half an 8-bit level per channel (gain: sigma = half a level at the white
  // level found, linear and relative, / sqrt(3), for each image); its 8 x 8
  // quantisation moves a blurred, low-contrast dot in every channel, green
  // included, by a few hundredths of a pixel much alike over the ring (every
  // magnification: jpeg_magnification_sigma, measured on validate's captures
  // up to 1.5e-4 at 2.25 D with standard errors of 3.5e-5 without it). On top
  // of that, for red and blue in quadrature, a fraction of the lateral colour
  // itself (|M_c - M_g|, the larger of the fitted and the paper's-dispersion
  // one, over both meridians), jpeg_chroma_lateral_fraction / sqrt(dots): the
  // codec's chroma quantisation erases or distorts part of the red/blue
  // fringes of blurred dots. Measured on validate's wave-optics captures
  // (JPEG 90) with its earlier 12-dot chart (radius 8 px): red/blue minus
  // green magnification errors up to 0.57 of the lateral colour, i.e. sigma
  // 0.29 (half that) = 1.0 / sqrt(12); with today's 28 dots of radius 16 px
  // and the colour rounding undone the indices land within 0.5 of these
  // standard errors, on this library's 150-dot tests within 2.
  bool jpeg_systematics = true;
  // With jpeg_systematics: first undo the JPEG decoder's rounded colour
  // conversion (calibration/jpeg_colour.h), which otherwise shrinks red's
  // fringes and stretches blue's alike at every dot. Off where the images
  // come from ReadJpegExactColour (the chroma as coded, nothing to undo:
  // `lgtsim calibrate` with JPEG files).
  bool undo_jpeg_colour = true;
  // The inputs' JPEG quantisation (jpeg_colour.h: ReadJpegExactColour gives
  // the file's own tables), reference and capture. With it the gains' JPEG
  // term is the flat-area error the tables leave at each shot's white
  // (FlatAreaLevelError, through the sRGB slope and the tone curve there);
  // unknown (images decoded elsewhere, RGB-rounded): half a level of each
  // shot's white / sqrt(3).
  std::array<std::optional<JpegQuantisation>, 2> jpeg_quantisation;
  double jpeg_magnification_sigma = 5e-5;
  // A clear trial lens's transmission is grey within this (its Fresnel
  // losses at n_r = 1.4998 and n_b = 1.5152 differ by 0.3 %; the paper's
  // transmissions 0.925 / 0.918 / 0.905 by 2.2 % red to blue): gains whose
  // red / green or blue / green differ from 1 by more (and 3 standard
  // errors) are warned of as a white-balance change between the shots.
  double max_lens_colour_change = 0.025;
  double jpeg_chroma_lateral_fraction = 1.0;
  // What the photographs alone cannot show (calibration/capture_checks.h).
  // Exposure: the capture's light over the reference's (t / N^2 x ISO),
  // given (--exposure-ratio), else from both files' metadata (exposure), else
  // taken as 1; the gains are divided by it. exposure_tolerance: its relative
  // uncertainty, a budget term of every gain (0: taken as exact). A gain
  // above 1 beyond 3 standard errors is refused (more light through a lens
  // than without it); one below min_clear_transmission with the exposure
  // unknown is warned of (the reference exposed more, or a tinted lens).
  std::optional<double> exposure_ratio;
  std::array<std::optional<ExposureSettings>, 2> exposure;
  double exposure_tolerance = 0;
  double min_clear_transmission = 0.88;
  // The images are linear light (RAW, linear TIFF): no tone curve to fit or
  // assume. Else, without a step wedge in the layout, sRGB's curve is assumed
  // and the gains carry a tone-curve term: the camera's curve's log-log slope
  // off sRGB's by up to tone_slope_tolerance (relative) at the white level.
  bool linear_input = false;
  double tone_slope_tolerance = 0.2;
  // The lens's tilt (--tilt DEG[,AXIS]): the fit uses the tilted lens's
  // powers (core/spectacle_lens.h's TiltedLens), within given_tilt_tolerance_deg.
  // Not given: a sphere's tilt is measured from its meridians'
  // magnifications (a tilt beyond 3 standard errors is warned of); a
  // cylinder's cannot be told from its vertex distance, and v's standard
  // error carries a tilt of up to tilt_tolerance_deg about the worst axis.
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
//                 detected tilt's whole effect), a cylinder's stated
//                 tolerance, a given tilt's tolerance (v, indices).
// A sphere's camera-scale ambiguity is not in v's nor the indices' standard
// errors: it is an interval (LensCalibration::vertex_interval_m,
// index_scale_halfwidth), not a random error.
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
  // Step 2: magnifications [channel][0 = axis, 1 = perp], RGB order.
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
