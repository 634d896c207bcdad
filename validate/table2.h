// The paper's Table 2 (section 5.2.1, appendix A) against modelled captures:
// for each trial lens, the camera records the chart with the lens (the
// capture) and without it (the reference); the reference is brought to the
// capture's geometry and brightness (Corrections), the tree simulates the
// lens's blur on it with one plane at the chart's distance, with chromatic
// aberration (each channel through its own effective power, from the
// reference in that channel's own magnification: longitudinal and lateral
// colour) and without (the nominal mu_y power, green's magnification for
// every channel, as the paper), and both are compared with the capture by
// SSIM and PSNR (validate/metrics.h).
//
// Corrections is the hook for the calibration (issue 6): NominalCorrections
// derives it from the known lens as the paper's appendix does (magnification
// eq. 5 about the image centre, effective powers S M, chromatic powers, the
// brightness ratio of white patches); a fitted one (a JSON file with the same
// keys, CorrectionsFromJson) replaces it per row, or a CorrectionsFitter (the
// calibration's CalibrateCapture on the row's own reference and capture,
// calibration/table2_fit.h: validate does not link the calibration, so the
// caller hands it in) fits it per row. Either way the nominal corrections are
// simulated too and both sets of figures are reported.
//
// The captures are modelled by wave optics (validate/capture.h), not
// photographed; user photographs can replace them per row (Table2Input).
#pragma once
#include <opencv2/core.hpp>
#include <nlohmann/json.hpp>

#include <array>
#include <functional>
#include <limits>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "validate/capture.h"
#include "validate/chart.h"
#include "validate/metrics.h"

namespace lgtsim {

struct PaperRow {
  int row = 0;
  double sphere_D = 0, cylinder_D = 0, axis_deg = 0;
  double ssim_ca = 0, psnr_ca = 0, ssim_nca = 0, psnr_nca = 0;  // the paper's figures
};
// Table 2's five lenses and figures (optics-model.md).
const std::vector<PaperRow>& PaperTable2();

struct Corrections {
  std::string source = "nominal (appendix A)";
  cv::Matx23d geometry = cv::Matx23d(1, 0, 0, 0, 1, 0);  // reference pixel -> capture pixel (green; NCA)
  // Lateral colour: each channel's own map (its magnification M_c), used by
  // the CA simulation when `lateral_colour` is set; NCA warps every channel
  // with `geometry`, as the paper does.
  bool lateral_colour = false;
  std::array<cv::Matx23d, 3> channel_geometry = {cv::Matx23d(1, 0, 0, 0, 1, 0), cv::Matx23d(1, 0, 0, 0, 1, 0),
                                                 cv::Matx23d(1, 0, 0, 0, 1, 0)};
  std::array<double, 3> gain = {1, 1, 1};                // capture / reference, linear light
  double axis_deg = 0;                                   // the simulated cylinder axis
  std::array<double, 3> power_axis_D{}, power_across_D{};  // effective powers per channel (CA)
  double nominal_axis_D = 0, nominal_across_D = 0;         // effective powers at mu_y (NCA)
};
nlohmann::json CorrectionsToJson(const Corrections& c);
// Reads those keys, at the top level or under "corrections" (lgtsim calibrate's
// output); throws on missing keys.
Corrections CorrectionsFromJson(const nlohmann::json& j);

// Per-channel brightness ratio capture / reference over the central half of
// every white patch that stays inside the capture after `geometry` (appendix A).
std::array<double, 3> WhitePatchGain(const ChartLayout& layout, const cv::Matx23d& geometry, const cv::Mat& reference8,
                                     const cv::Mat& capture8);

// The appendix's corrections for `lens` (the vertex distance and axis as given,
// so a sweep can pass wrong ones), brightness from the white patches.
Corrections NominalCorrections(const TrialLens& lens, const ChartLayout& layout, const cv::Mat& reference8,
                               const cv::Mat& capture8);

// What a calibration fitted, for the report; NaN where it did not fit it.
struct FitSummary {
  static constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  double vertex_m = kNaN, vertex_std_m = kNaN;
  std::array<double, 3> gain_std{kNaN, kNaN, kNaN};
  std::array<double, 3> refractive_index{kNaN, kNaN, kNaN}, refractive_index_std{kNaN, kNaN, kNaN};
  bool dispersion_resolved = false;
  double rms_residual_px = kNaN;
  std::vector<std::string> warnings;
  nlohmann::json details;  // the calibration's own JSON (lgtsim calibrate's keys)
};
struct FittedCorrections {
  Corrections corrections;
  FitSummary fit;
};
// One row's images and what is known of it, for a CorrectionsFitter.
struct FitInput {
  int row = 0;
  TrialLens lens;              // the nominal lens (vertex distance: the setup's)
  ChartLayout layout;          // fiducials and white patches in the images' pixels
  cv::Mat reference8, capture8;  // CV_8UC3 sRGB
  bool jpeg = true;            // the images went through JPEG
};
// Fits a row's corrections from its images; throws lgtsim::Error when it cannot.
using CorrectionsFitter = std::function<FittedCorrections(const FitInput&)>;

struct SimulationSettings {
  double distance_m = 7.0, focus_m = 7.0, pupil_mm = 4.0, focal_px = 0;
  int rays = 0;  // 0: enough that neighbouring rays land ~1/6 px apart, at least the paper's 314 (-> 317)
};
struct Simulation {
  cv::Mat ca, nca;  // CV_8UC3 sRGB
  int rays = 0;     // pupil-grid rays used
  double render_ms = 0;
};
// The tree (one plane at distance_m) on the corrected reference.
Simulation SimulateCapture(const cv::Mat& reference8, const Corrections& corrections, const SimulationSettings& settings);

// One row's input: modelled (empty paths) or a user's photographs.
struct RowPhotos {
  std::string reference, capture;
};

struct Table2Options {
  ChartOptions chart;               // the modelled chart
  CameraModel camera;               // focal_px 0 = the chart's
  double vertex_m = 0.054, transmission = 0.92;
  uint64_t seed = 1;
  int rays = 0;
  std::vector<int> rows;            // empty = all five
  std::map<int, RowPhotos> photos;  // rows measured on photographs
  std::optional<ChartLayout> photo_layout;   // white patches in the photographs' pixels
  std::map<int, Corrections> corrections;    // fitted corrections replacing the nominal ones (from files)
  CorrectionsFitter fitter;                  // fits each other row's corrections; empty: the nominal ones
  // What the simulation assumes (the sweeps make them wrong): vertex distance
  // (< 0 = the true one) and an error added to the axis.
  double assumed_vertex_m = -1, axis_error_deg = 0;
};

struct Table2Row {
  PaperRow paper;
  ImageComparison ca, nca;
  std::string source;  // "model" or "photographs"
  Corrections corrections;  // what ca / nca used: fitted (or from a file) when there are such, else nominal
  Simulation simulation;
  std::string corrections_kind = "nominal";  // "nominal", "fitted" (the fitter) or "file" (Table2Options::corrections)
  std::optional<FitSummary> fit;             // the fitter's figures ("fitted" rows)
  // The nominal (appendix A) corrections and their figures; equal to the above on "nominal" rows.
  Corrections nominal;
  ImageComparison ca_nominal, nca_nominal;
  cv::Mat reference, capture;  // CV_8UC3
  std::vector<uchar> reference_jpeg, capture_jpeg;  // modelled rows
  nlohmann::json truth;
};

// Validates every input first (sizes, files, axes), then runs the rows.
std::vector<Table2Row> RunTable2(const Table2Options& options);

// table2.csv: row,S,C,axis,ssim_ca,psnr_ca,ssim_nca,psnr_nca (the corrections
// used: fitted where there are such), then ssim_ca_nominal,psnr_ca_nominal,
// ssim_nca_nominal,psnr_nca_nominal, corrections (nominal|fitted|file),
// v_fit_mm,v_fit_std_mm, gain_r,gain_g,gain_b (used), mu_r_fit,mu_b_fit
// (nan where not fitted).
std::string Table2Csv(const std::vector<Table2Row>& rows);
std::string Table2Markdown(const std::vector<Table2Row>& rows, const Table2Options& options);

// Where agreement breaks: more noise (ISO), a wrong vertex distance, a wrong
// axis; and the paper's 314 rays. CSV: sweep,row,value,ssim_ca,psnr_ca,ssim_nca,psnr_nca.
// The sweeps vary what the nominal compensation assumes: they run without the
// fitter.
std::string Table2Sweeps(const Table2Options& options);

}  // namespace lgtsim
