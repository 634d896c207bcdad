// lgtsim: simulate how an eye with myopia, hyperopia or astigmatism sees an
// RGB-D scene, with light-gathering trees (and the methods it is measured
// against). A thin layer of subcommands over the libraries.
#include <CLI/CLI.hpp>

#include <cstdio>
#include <exception>

#include "app/commands.h"
#include "core/error.h"

int main(int argc, char** argv) {
  CLI::App app{
      "lgtsim: real-time simulation of accommodation and low-order aberrations of the eye with "
      "light-gathering trees (Cunha Lima et al.). Distances in metres, powers in diopters, the pupil in mm, "
      "angles in degrees."};
  app.require_subcommand(1);
  lgtsim::cli::AddRenderCommand(app);
  lgtsim::cli::AddPsfCommand(app);
  lgtsim::cli::AddCalibrateCommand(app);
  lgtsim::cli::AddTraceCommand(app);
  lgtsim::cli::AddCompareCommand(app);
  lgtsim::cli::AddTable2Command(app);
  lgtsim::cli::AddChartCommand(app);
  lgtsim::cli::AddCaptureCommand(app);
  lgtsim::cli::AddBenchCommand(app);
  lgtsim::cli::AddStudyCommand(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  } catch (const lgtsim::Error& e) {
    std::fprintf(stderr, "lgtsim: %s\n", e.what());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "lgtsim: error: %s\n", e.what());
    return 2;
  }
  return 0;
}
