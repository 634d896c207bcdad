// The corrections that bring the no-lens reference photograph of a chart to
// what the camera records through a trial lens (paper appendix A), so that a
// simulation of the lens's blur on it can be compared with the capture pixel
// for pixel (experiments/table2.h):
//   - geometry: the 2x3 map reference pixel -> capture pixel (green's; the
//     magnification per meridian about the optical centre, plus whatever
//     pose a calibration fitted), and with lateral colour each channel's own;
//   - gain: capture / reference brightness per channel, linear light (the
//     lens's transmission);
//   - the lens axis and its effective powers S M per meridian, nominal (mu_y)
//     and per channel (chromatic).
// NominalCorrections derives them from the known lens as the appendix does
// (core/spectacle_lens.h; brightness from the ratio of white patches); the
// calibration fits them (calibration/lens_calibration.h,
// LensCalibration::corrections). The JSON form (CorrectionsToJson) is what
// `lgtsim table2` writes per row and reads back with --corrections, and what
// `lgtsim calibrate` writes under "corrections". Errors throw lgtsim::Error.
#pragma once
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include <array>
#include <string>

#include "core/spectacle_lens.h"
#include "validate/chart.h"

namespace lgtsim {

struct Corrections {
  std::string source = "nominal (appendix A)";
  cv::Matx23d geometry = cv::Matx23d(1, 0, 0, 0, 1, 0);  // reference pixel -> capture pixel (green; NCA)
  // Lateral colour: each channel's own map (its magnification M_c), used by
  // the CA simulation when `lateral_colour` is set; NCA warps every channel
  // with `geometry`, as the paper does.
  bool lateral_colour = false;
  std::array<cv::Matx23d, 3> channel_geometry = {cv::Matx23d(1, 0, 0, 0, 1, 0), cv::Matx23d(1, 0, 0, 0, 1, 0),
                                                 cv::Matx23d(1, 0, 0, 0, 1, 0)};
  std::array<double, 3> gain = {1, 1, 1};                  // capture / reference, linear light
  double axis_deg = 0;                                     // the simulated cylinder axis
  std::array<double, 3> power_axis_D{}, power_across_D{};  // effective powers per channel (CA)
  double nominal_axis_D = 0, nominal_across_D = 0;         // effective powers at mu_y (NCA)
};

// Keys: source, geometry (2x3), gain, axis_deg, power_axis_D, power_across_D,
// nominal_axis_D, nominal_across_D, and channel_geometry (three 2x3, R G B)
// when lateral_colour is set.
nlohmann::json CorrectionsToJson(const Corrections& c);
// Reads those keys, at the top level or under "corrections" (lgtsim
// calibrate's output); throws on missing keys or malformed matrices.
Corrections CorrectionsFromJson(const nlohmann::json& j);

// Per-channel brightness ratio capture / reference over the central half of
// every white patch that stays inside the capture after `geometry` (appendix
// A); the images CV_8UC3 sRGB.
std::array<double, 3> WhitePatchGain(const ChartLayout& layout, const cv::Matx23d& geometry,
                                     const cv::Mat& reference8, const cv::Mat& capture8);

// The appendix's corrections for `lens` (its vertex distance and axis as
// given, so a sweep can pass wrong ones): magnifications about the image
// centre, effective and chromatic powers, lateral colour, brightness from the
// white patches.
Corrections NominalCorrections(const TrialLens& lens, const ChartLayout& layout, const cv::Mat& reference8,
                               const cv::Mat& capture8);

}  // namespace lgtsim
