// One `lgtsim calibrate` as a value: its options (CalibrateArgs, bound by
// AddCalibrateOptions) and the fit (RunCalibration: the same checks, reads
// and calibration::CalibrateCapture call the command makes). The command
// (app/cmd_calibrate.cpp) and the Python package's lgtsim.calibrate both
// run through these, so a keyword there is the command's flag, checked and
// fitted the same way, and gives the same JSON (CalibrationJson).
#pragma once
#include <CLI/CLI.hpp>

#include <string>

#include <nlohmann/json.hpp>

#include "calibration/lens_calibration.h"

namespace lgtsim::cli {

struct CalibrateArgs {
  std::string reference, capture, lens, layout, center, json, camera, jpeg_systematics = "auto", tilt;
  double vertex_guess_mm = 54, distance_m = 0, pupil_mm = 4.0, focal_px = 0, scale_tolerance_pct = 0.05;
  double exposure_ratio = 0;  // 0: from the files' metadata, else taken as 1
  bool strict = false;
};

// Every calibrate flag but --json (the command's output) bound to `a`.
void AddCalibrateOptions(CLI::App* app, CalibrateArgs& a);

// Checks the options, reads both photographs and fits the lens; throws
// lgtsim::Error naming the flag at fault.
calibration::LensCalibration RunCalibration(const CalibrateArgs& a);

// The JSON `calibrate --json` writes: calibration::ToJson plus how each
// input's colour was decoded (colour_decoding: "ycbcr" or "rgb").
nlohmann::json CalibrationJson(const CalibrateArgs& a, const calibration::LensCalibration& c);

}  // namespace lgtsim::cli
