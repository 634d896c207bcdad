// The paper's Table 2 (section 5.2.1, appendix A) against modelled captures:
// for each trial lens, the camera records the chart with the lens (the
// capture) and without it (the reference); the reference is brought to the
// capture's geometry and brightness (Corrections), the tree simulates the
// lens's blur on it with one plane at the chart's distance, with chromatic
// aberration (each channel through its own effective power) and without
// (the nominal mu_y power), and both are compared with the capture by SSIM
// and PSNR (validate/metrics.h).
//
// Corrections is the hook for the calibration (issue 6): NominalCorrections
// derives it from the known lens as the paper's appendix does (magnification
// eq. 5 about the image centre, effective powers S M, chromatic powers, the
// brightness ratio of white patches); a fitted one (a JSON file with the same
// keys, CorrectionsFromJson) replaces it per row.
//
// The captures are modelled by wave optics (validate/capture.h), not
// photographed; user photographs can replace them per row (Table2Input).
#pragma once
#include <opencv2/core.hpp>
#include <nlohmann/json.hpp>

#include <array>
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
  cv::Matx23d geometry = cv::Matx23d(1, 0, 0, 0, 1, 0);  // reference pixel -> capture pixel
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
  std::map<int, Corrections> corrections;    // fitted corrections replacing the nominal ones
  // What the simulation assumes (the sweeps make them wrong): vertex distance
  // (< 0 = the true one) and an error added to the axis.
  double assumed_vertex_m = -1, axis_error_deg = 0;
};

struct Table2Row {
  PaperRow paper;
  ImageComparison ca, nca;
  std::string source;  // "model" or "photographs"
  Corrections corrections;
  Simulation simulation;
  cv::Mat reference, capture;  // CV_8UC3
  std::vector<uchar> reference_jpeg, capture_jpeg;  // modelled rows
  nlohmann::json truth;
};

// Validates every input first (sizes, files, axes), then runs the rows.
std::vector<Table2Row> RunTable2(const Table2Options& options);

std::string Table2Csv(const std::vector<Table2Row>& rows);
std::string Table2Markdown(const std::vector<Table2Row>& rows, const Table2Options& options);

// Where agreement breaks: more noise (ISO), a wrong vertex distance, a wrong
// axis; and the paper's 314 rays. CSV: sweep,row,value,ssim_ca,psnr_ca,ssim_nca,psnr_nca.
std::string Table2Sweeps(const Table2Options& options);

}  // namespace lgtsim
