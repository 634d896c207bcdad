// The paper's Table 2 (section 5.2.1, appendix A) against modelled captures:
// for each trial lens, the camera records the chart with the lens (the
// capture) and without it (the reference); the reference is brought to the
// capture's geometry and brightness (validate/corrections.h), the tree
// simulates the lens's blur on it with one plane at the chart's distance,
// with chromatic aberration (each channel through its own effective power,
// from the reference in that channel's own magnification: longitudinal and
// lateral colour) and without (the nominal mu_y power, green's magnification
// for every channel, as the paper), and both are compared with the capture by
// SSIM and PSNR (validate/metrics.h).
//
// The corrections of a row are the nominal ones (NominalCorrections, from the
// known lens as the paper's appendix derives them), or those read from a file
// (Table2Options::corrections), or, with Table2Options::calibrate, fitted by
// the calibration (calibration::CalibrateCapture on the row's own reference
// and capture). Either way the nominal corrections are simulated too and both
// sets of figures are reported.
//
// The experiments layer: above validate (capture model, chart, metrics,
// corrections), the calibration and the tree (lgt). The captures are
// modelled by wave optics (validate/capture.h), not photographed; user
// photographs can replace them per row (Table2Options::photos).
#pragma once
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include <array>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "calibration/lens_calibration.h"
#include "core/error.h"
#include "core/spectacle_lens.h"
#include "validate/capture.h"
#include "validate/chart.h"
#include "validate/corrections.h"
#include "validate/metrics.h"

namespace lgtsim {

struct PaperRow {
  int row = 0;
  double sphere_D = 0, cylinder_D = 0, axis_deg = 0;
  double ssim_ca = 0, psnr_ca = 0, ssim_nca = 0, psnr_nca = 0;  // the paper's figures
};
// Table 2's five lenses and figures (optics-model.md).
const std::vector<PaperRow>& PaperTable2();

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
Simulation SimulateCapture(const cv::Mat& reference8, const Corrections& corrections,
                           const SimulationSettings& settings);

// One row's input: modelled (empty paths) or a user's photographs.
struct RowPhotos {
  std::string reference, capture;
};

struct Table2Options {
  ChartOptions chart;  // the modelled chart
  CameraModel camera;  // focal_px 0 = the chart's
  double vertex_m = 0.054, transmission = 0.92;
  uint64_t seed = 1;
  int rays = 0;
  std::vector<int> rows;                    // empty = all five
  std::map<int, RowPhotos> photos;          // rows measured on photographs
  std::optional<ChartLayout> photo_layout;  // white patches in the photographs' pixels
  std::map<int, Corrections> corrections;   // fitted corrections replacing the nominal ones (from files)
  // Fit each other row's corrections with the calibration (false: the
  // nominal ones). `calibration` supplies its options but the layout and the
  // JPEG systematics, which each row sets (the chart's layout; on for
  // modelled rows and JPEG photographs).
  bool calibrate = false;
  calibration::CalibrationOptions calibration;
  // What the simulation assumes (the sweeps make them wrong): vertex distance
  // (< 0 = the true one) and an error added to the axis.
  double assumed_vertex_m = -1, axis_error_deg = 0;
};

struct Table2Row {
  PaperRow paper;
  ImageComparison ca, nca;
  std::string source;       // "model" or "photographs"
  Corrections corrections;  // what ca / nca used: fitted (or from a file) when there are such, else nominal
  Simulation simulation;
  // "nominal", "fitted" (the calibration) or "file" (Table2Options::corrections)
  std::string corrections_kind = "nominal";
  std::optional<calibration::LensCalibration> fit;  // the calibration's fit ("fitted" rows)
  // The nominal (appendix A) corrections and their figures; equal to the above on "nominal" rows.
  Corrections nominal;
  ImageComparison ca_nominal, nca_nominal;
  cv::Mat reference, capture;                       // CV_8UC3
  std::vector<uchar> reference_jpeg, capture_jpeg;  // modelled rows
  nlohmann::json truth;
};

// A row whose calibration failed or did not converge (Table2Options::calibrate
// false runs it with the nominal corrections instead).
class RowCalibrationError : public Error {
 public:
  RowCalibrationError(int row, const std::string& message) : Error(message), row(row) {}
  int row;
};

// Validates every input first (sizes, files, axes), then runs the rows.
// Throws RowCalibrationError for a failed fit, Error for anything else.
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
// calibration.
std::string Table2Sweeps(const Table2Options& options);

}  // namespace lgtsim
