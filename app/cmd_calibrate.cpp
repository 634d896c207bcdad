// lgtsim calibrate: fit a trial lens' vertex distance (from its magnification),
// transmission and dispersion from a reference and a capture of an eye chart.

#include <cmath>
#include <cstdio>
#include <memory>
#include <sstream>

#include "app/calibrate_job.h"
#include "app/cli_options.h"
#include "app/commands.h"
#include "app/messages.h"
#include "calibration/lens_calibration.h"
#include "core/error.h"
#include "core/eye.h"
#include "core/image.h"
#include "core/text_io.h"

namespace lgtsim::cli {

namespace {

struct CalibrateCommand {
  CalibrateArgs args;

  void Run() const {
    const CalibrateArgs& a = args;
    RequireWritableTextPath(a.json);  // fail before the long fit, not after
    RequireDistinctFiles({{"--json", a.json}}, {{"--reference", a.reference},
                                                {"--capture", a.capture},
                                                {"--layout", a.layout},
                                                {"--camera", a.camera}});
    const calibration::LensCalibration c = RunCalibration(a);
    WriteTextFile(a.json, CalibrationJson(a, c).dump(2) + "\n");  // core/text_io.h: atomic
    for (const std::string& w : c.warnings) std::fprintf(stderr, "lgtsim: warning: %s\n", w.c_str());
    const auto m = c.Magnification();
    Info(
        "lgtsim: %d fiducials, rms %.3f px: magnification %.5f / %.5f, vertex distance %.2f +- %.2f mm, "
        "gain %.4f %.4f %.4f%s -> %s\n",
        c.fiducials_matched, c.rms_residual_px, m[0], m[1], c.vertex_distance_m.value * 1000,
        c.vertex_distance_m.std * 1000, c.gain[0].value, c.gain[1].value, c.gain[2].value,
        c.converged ? "" : " (NOT converged)", a.json.c_str());
  }
};

}  // namespace

void AddCalibrateCommand(CLI::App& app) {
  auto cmd = std::make_shared<CalibrateCommand>();
  CLI::App* sub = app.add_subcommand(
      "calibrate",
      "Fit a trial lens from photographs of an eye chart with dot fiducials taken without it (reference) and "
      "through it (capture): its magnification along and across its axis about the optical centre, hence its "
      "vertex distance for the nominal power (M = 1 / (1 - v P)), its transmission per channel from the "
      "white "
      "areas, and its dispersion (refractive index per channel, green fixed at mu_y = 1.5085). Writes JSON.");
  AddCalibrateOptions(sub, cmd->args);
  sub->add_option("--json", cmd->args.json, "output JSON file")->required();
  sub->callback([cmd] { cmd->Run(); });
}

}  // namespace lgtsim::cli
