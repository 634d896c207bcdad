// lgtsim chart: an eye chart for a viewing distance, with its layout JSON.
#include <cstdio>
#include <memory>

#include "app/cli_options.h"
#include "app/commands.h"
#include "app/messages.h"
#include "core/error.h"
#include "core/image.h"
#include "core/text_io.h"
#include "validate/chart.h"

namespace lgtsim::cli {

namespace {

struct ChartCommand {
  ChartOptions o;
  std::string output, layout;

  void Run() const {
    RequireWritableImagePath(output);
    const std::string layout_path = layout.empty() ? DefaultLayoutPath(output) : layout;
    Require(layout_path != output, "the layout would overwrite the chart: name it with --layout");
    RequireWritableTextPath(layout_path);
    const Chart chart = DrawChart(o);
    WriteImage(output, chart.image);
    WriteChartLayout(layout_path, chart.layout);
    Info(
        "lgtsim: %dx%d chart for %.2f m at %.1f px focal length: %zu optotypes (logMAR %.1f to %.1f), "
        "%zu fiducials, %zu white patches -> %s, %s\n",
        o.width, o.height, o.distance_m, o.focal_px, chart.layout.optotypes.size(),
        chart.layout.optotypes.front().logmar, chart.layout.optotypes.back().logmar,
        chart.layout.fiducials.size(), chart.layout.white_patches.size(), output.c_str(),
        layout_path.c_str());
  }
};

}  // namespace

void AddChartCommand(CLI::App& app) {
  auto cmd = std::make_shared<ChartCommand>();
  CLI::App* sub = app.add_subcommand("chart",
                                     "Draw an eye chart: rows of tumbling E's sized in logMAR (letter height "
                                     "5 x 10^logMAR arcmin at one pixel = "
                                     "1/focal_px rad), dot fiducials and white patches; the layout (pixel "
                                     "coordinates, x right, y down) goes to "
                                     "a JSON file beside it.");
  ChartOptions& o = cmd->o;
  sub->add_option("-o,--output", cmd->output, "chart image (.png: 8-bit sRGB; .exr: linear)")->required();
  sub->add_option("--layout", cmd->layout, "layout JSON [default: the chart's name with .json]");
  sub->add_option("--distance", o.distance_m, "viewing distance, m")
      ->check(InRange(0.1, 100, "m"))
      ->capture_default_str();
  sub->add_option("--focal-px", o.focal_px,
                  "focal length in pixels of the camera that views it (the paper's)")
      ->check(InRange(kMinFocalPx, kMaxFocalPx, "px"))
      ->capture_default_str();
  sub->add_option("--width", o.width, "pixels")
      ->check(WholeInRange(16, kMaxImageSide))
      ->capture_default_str();
  sub->add_option("--height", o.height, "pixels")
      ->check(WholeInRange(16, kMaxImageSide))
      ->capture_default_str();
  sub->add_option("--logmar-max", o.logmar_max, "largest row (rows that do not fit are left out)")
      ->check(InRange(-1, 3, "logMAR"))
      ->capture_default_str();
  sub->add_option("--logmar-min", o.logmar_min, "smallest row")
      ->check(InRange(-1, 3, "logMAR"))
      ->capture_default_str();
  sub->add_option("--letters", o.letters_per_row, "optotypes per row")
      ->check(WholeInRange(1, 100))
      ->capture_default_str();
  sub->add_option("--ink", o.ink, "linear reflectance of the print (paper = 1)")
      ->check(InRange(0, 1, ""))
      ->capture_default_str();
  sub->add_option("--fiducials-per-row", o.fiducials_per_row, "dots along the top and along the bottom")
      ->check(WholeInRange(0, 1000))
      ->capture_default_str();
  sub->add_option("--fiducials-per-side", o.fiducials_per_side,
                  "dots on the left and on the right, between the rows")
      ->check(WholeInRange(0, 1000))
      ->capture_default_str();
  sub->add_flag(
      "--step-wedge", o.step_wedge,
      "add a grey step wedge (reflectances 0.05 to 0.8) below the letters, from which `calibrate` fits the "
      "camera's tone curve (layout: grey_steps)");
  sub->add_option(
         "--fiducial-radius", o.fiducial_radius_px,
         "dot radius, px (0: 2.3 % of the short side; larger dots keep their colour fringes through JPEG "
         "under strong defocus)")
      ->check(InRange(0, 1000, "px"))
      ->capture_default_str();
  sub->add_option("--seed", o.seed, "E orientations")
      ->check(WholeInRange(0, kMaxSeed))
      ->capture_default_str();
  sub->callback([cmd] { cmd->Run(); });
}

}  // namespace lgtsim::cli
