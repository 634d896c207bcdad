// Command-line options of the modelled lens capture shared by `capture` and
// `table2`: the trial lens's vertex distance and transmission, and the
// camera's sensor (pupil, full well, read noise, white level, JPEG quality).
#pragma once
#include <CLI/CLI.hpp>

#include <string>

#include "validate/capture.h"

namespace lgtsim::cli {

// --vertex-mm (millimetres on the command line, metres in `vertex_m`) and --transmission.
inline void AddTrialLensOptions(CLI::App* sub, double& vertex_m, double& transmission) {
  sub->add_option("--vertex-mm", vertex_m, "vertex distance, mm")
      ->transform([](std::string v) {
        try {
          return std::to_string(std::stod(v) / 1000);
        } catch (const std::exception&) {
          throw CLI::ValidationError("--vertex-mm", "'" + v + "' is not a number of millimetres");
        }
      })
      ->default_str("54");
  sub->add_option("--transmission", transmission, "trial lens transmission")->capture_default_str();
}

// The sensor and camera pupil (defaults: the paper's camera at ISO 100, APS-C).
inline void AddCameraOptions(CLI::App* sub, CameraModel& camera) {
  sub->add_option("--pupil", camera.pupil_mm, "camera entrance pupil, mm")->capture_default_str();
  sub->add_option("--full-well", camera.full_well_e, "sensor full well, electrons")->capture_default_str();
  sub->add_option("--read-noise", camera.read_noise_e, "read noise, electrons")->capture_default_str();
  sub->add_option("--white-level", camera.white_level, "chart white as a fraction of full scale")
      ->capture_default_str();
  sub->add_option("--jpeg-quality", camera.jpeg_quality, "JPEG quality of the captures, 1..100 (0: no JPEG)")
      ->capture_default_str();
}

}  // namespace lgtsim::cli
