// Command-line options of the modelled lens capture shared by `capture` and
// `table2`: the trial lens's vertex distance and transmission, and the
// camera's sensor (pupil, full well, read noise, white level, JPEG quality).
#pragma once
#include <CLI/CLI.hpp>

#include <string>

#include "app/cli_options.h"
#include "validate/capture.h"

namespace lgtsim::cli {

// --vertex-mm (millimetres on the command line, metres in `vertex_m`) and --transmission.
inline void AddTrialLensOptions(CLI::App* sub, double& vertex_m, double& transmission) {
  sub->add_option("--vertex-mm", vertex_m, "vertex distance, mm")
      ->transform([](std::string v) {
        double mm = 0;
        size_t used = 0;
        try {
          mm = std::stod(v, &used);
        } catch (const std::exception&) {
        }
        if (used == 0 || used != v.size())
          throw CLI::ValidationError("'" + v + "' is not a number of millimetres");
        if (!(mm >= 0 && mm <= 100)) throw CLI::ValidationError(v + " is outside 0..100 mm");
        return std::to_string(mm / 1000);
      })
      ->default_str("54");
  sub->add_option("--transmission", transmission, "trial lens transmission")
      ->check(InRange(0, 1, ""))
      ->capture_default_str();
}

// The sensor and camera pupil (defaults: the paper's camera at ISO 100, APS-C).
inline void AddCameraOptions(CLI::App* sub, CameraModel& camera) {
  sub->add_option("--pupil", camera.pupil_mm, "camera entrance pupil, mm")
      ->check(InRange(0.5, 100, "mm"))
      ->capture_default_str();
  sub->add_option("--full-well", camera.full_well_e, "sensor full well, electrons")
      ->check(InRange(1, 1e7, "electrons"))
      ->capture_default_str();
  sub->add_option("--read-noise", camera.read_noise_e, "read noise, electrons")
      ->check(InRange(0, 1e4, "electrons"))
      ->capture_default_str();
  sub->add_option("--white-level", camera.white_level, "chart white as a fraction of full scale")
      ->check(InRange(0, 1, ""))
      ->capture_default_str();
  sub->add_option("--jpeg-quality", camera.jpeg_quality, "JPEG quality of the captures, 1..100 (0: no JPEG)")
      ->check(WholeInRange(0, 100))
      ->capture_default_str();
}

}  // namespace lgtsim::cli
