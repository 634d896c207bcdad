// The calibration's data, in the manner of Ceres' examples/bal_problem.h:
// the photographs as the steps use them (step 0: JPEG colour rounding
// undone, tone curve, falloff), the fiducials found in the reference, matched
// in the capture and centroided per channel (step 1), and the white cells the
// gain is measured on (step 4). What lens_calibration.h's steps measure, before
// any lens is fitted to it. Internal to lgtsim_calibration.
#pragma once
#include <opencv2/core.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <vector>

#include "calibration/fiducials.h"
#include "calibration/lens_calibration.h"

namespace lgtsim::calibration::detail {

// RefineCentroid's background ring reaches this far beyond its window.
inline constexpr double kRingReachPx = 6.0;

// A reference fiducial found in the capture.
struct Found {
  int ref = -1;  // index into the reference fiducials
  Centroid cap;
};

// One fiducial's centroids, per channel, in both photographs (step 1d).
struct DotPair {
  std::array<cv::Point2d, 3> ref, cap;  // per channel
};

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

// The photographs every step works on (step 0).
struct Images {
  cv::Mat reference, capture;           // linear RGB, the JPEG colour rounding undone where it could be
  cv::Mat ref_gray, cap_gray;           // their channel means
  std::vector<cv::Mat> ref_ch, cap_ch;  // their channels: the fiducial centroids
  std::vector<cv::Mat> ref_gain_ch, cap_gain_ch;  // the channels as decoded: the gain
  cv::Mat ref_input, cap_input;                   // as given (8-bit levels, if any): the quantisation term
  ToneCurve tone;                                 // step 0c
};

// The reference's fiducials (step 1a).
struct ReferenceDots {
  std::vector<cv::Point2d> pts;                               // centres in the reference, px
  std::vector<double> radii;                                  // px
  cv::Matx23d layout_to_ref = cv::Matx23d(1, 0, 0, 0, 1, 0);  // layout pixel -> reference pixel
};

// Windows: wide enough for a dot blurred by a few radii, clear of its neighbours.
struct DotWindows {
  double r_dot = 0;        // median dot radius, px
  double search = 0;       // how far from its predicted place a dot is looked for
  double max_window = 0;   // the widest window clear of the neighbours' rings
  double wide_window = 0;  // the matching window
};

// The reference's fiducials found in the capture (steps 1b-1c).
struct Matches {
  std::vector<Found> found;
  cv::Matx23d affine;  // reference -> capture, fitted to the matches
  int expected = 0;    // reference dots whose predicted place lies inside the capture
  int occluded = 0;    // of those, the ones whose background ring is not paper (fiducials.h)
};

// The capture's blur and the centroid windows that follow (step 1).
struct Blur {
  std::array<double, 2> sv{};               // singular values of the matches' affine map
  double capture_px = 0, reference_px = 0;  // blur radii
  double capture_std_px = 0;                // the capture's blur radius's standard error
  double ref_window = 0, cap_window = 0;    // the centroid windows that hold a blurred dot
};

inline constexpr int kCell = 16;  // px: cells of up to 16 x 16 reference pixels

// 1.4826 x median absolute deviation: sigma of the Gaussian core of `v`.
double RobustSigma(const std::vector<double>& v);
// The channels' mean.
cv::Mat Gray(const cv::Mat& rgb);
bool InsideWithMargin(const cv::Point2d& p, const cv::Size& s, double margin);

// ---- Step 0 (images.cpp) ----
// JPEG inputs: the decoder's rounded colour conversion undone where it can
// be inverted for nearly every pixel; the camera model's distortion undone.
Images PrepareImages(const cv::Mat& reference_in, const cv::Mat& capture_in, const CalibrationOptions& opt,
                     LensCalibration& out);
// 0c. The tone curve from the layout's step wedge; both shots mapped by it.
void FitToneCurve(Images& im, const ReferenceDots& dots, const CalibrationOptions& opt, LensCalibration& out);
// 0b. The camera's falloff fitted to the reference's white cells and divided
// out of both shots; `terms` of the field's series (fewer: the vignetting term).
inline constexpr int kFieldTerms = 8;
void FlattenFalloff(Images& im, const ReferenceDots& dots, const DotWindows& w, const CalibrationOptions& opt,
                    LensCalibration& out, int terms = kFieldTerms);
// White cells in the reference: the layout's patches, and bare paper.
std::vector<cv::Rect> LayoutWhiteCells(const ChartLayout& layout, const cv::Matx23d& layout_to_ref,
                                       cv::Size size, int margin);
std::vector<cv::Rect> PaperWhiteCells(const cv::Mat& ref_gray, double r_dot, int margin);

// ---- Step 1 (fiducial_matching.cpp) ----
ReferenceDots FindReferenceDots(const cv::Mat& ref_gray, const CalibrationOptions& opt);
// The focal length in the reference's pixels (0: unknown).
double FocalLength(const CalibrationOptions& opt, const ReferenceDots& d);
DotWindows WindowsFor(const ReferenceDots& d);
Matches MatchInCapture(const Images& im, const ReferenceDots& d, const DotWindows& w,
                       const cv::Matx23d& nominal, const CalibrationOptions& opt);
Blur EstimateBlur(const Images& im, const ReferenceDots& d, const DotWindows& w, const Matches& m);
std::vector<DotPair> ChannelCentroids(const Images& im, const ReferenceDots& d, const Matches& m,
                                      const Blur& b, int min_matched, LensCalibration& out);

}  // namespace lgtsim::calibration::detail
