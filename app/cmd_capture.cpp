// lgtsim capture: the modelled photograph of a chart through a trial lens
// (wave optics, validate/capture.h), its no-lens reference and the truth.
#include <cstdio>
#include <filesystem>
#include <memory>
#include <optional>

#include "app/capture_options.h"
#include "app/commands.h"
#include "app/messages.h"
#include "core/error.h"
#include "core/eye.h"
#include "core/image.h"
#include "core/text_io.h"
#include "validate/capture.h"
#include "validate/chart.h"

namespace lgtsim::cli {

namespace {

namespace fs = std::filesystem;

std::string Beside(const std::string& path, const std::string& suffix) {
  const fs::path p(path);
  return (p.parent_path() / (p.stem().string() + suffix)).string();
}

struct CaptureCommand {
  std::string chart_path, layout_path, output, reference, truth;
  TrialLens lens;
  CameraModel camera;
  std::optional<double> distance_m;
  uint64_t seed = 1;
  bool no_chromatic = false;

  void Run() {
    // Every check before any work; outputs are written only at the end.
    Require(IsJpegPath(output), "-o must name a .jpg: the capture is the camera's JPEG");
    const std::string ref_path = reference.empty() ? Beside(output, "_reference.jpg") : reference;
    const std::string truth_path = truth.empty() ? Beside(output, "_truth.json") : truth;
    Require(IsJpegPath(ref_path), "--reference must name a .jpg");
    Require(ref_path != output && truth_path != output && truth_path != ref_path,
            "the output names must differ");
    RequireWritableTextPath(output);
    RequireWritableTextPath(ref_path);
    RequireWritableTextPath(truth_path);
    RequireDistinctFiles({{"--output", output}, {"--reference", ref_path}, {"--truth", truth_path}},
                         {{"--chart", chart_path}, {"--layout", layout_path}});
    ValidateTrialLens(lens);
    const double frame_axis_deg = lens.axis_deg;
    lens.axis_deg = DisplayAxisFromClinical(frame_axis_deg);  // ISO 8429 on the frame -> the camera's view
    camera.chromatic = !no_chromatic;
    const cv::Mat chart = ReadColor(chart_path);
    std::optional<ChartLayout> layout;
    const std::string lp = layout_path.empty() ? DefaultLayoutPath(chart_path) : layout_path;
    if (!layout_path.empty() || fs::is_regular_file(lp)) {
      layout = ReadChartLayout(lp);
      Require(layout->width == chart.cols && layout->height == chart.rows,
              "layout '" + lp + "' is " + std::to_string(layout->width) + "x" +
                  std::to_string(layout->height) + " but the chart is " + std::to_string(chart.cols) + "x" +
                  std::to_string(chart.rows));
    }
    if (camera.focal_px <= 0) {
      Require(layout.has_value(), "give --focal-px, or a chart layout (--layout) that has it");
      camera.focal_px = layout->focal_px;
    }
    const double d = distance_m ? *distance_m : layout ? layout->distance_m : 7.0;
    const CaptureResult ref = CaptureChart(chart, d, std::nullopt, camera, seed * 2);
    const CaptureResult cap = CaptureChart(chart, d, lens, camera, seed * 2 + 1);
    nlohmann::json t = cap.truth;
    t["reference"] = ref.truth;
    t["reference_file"] = ref_path;
    t["chart"] = chart_path;
    // All three written before any is put in place: a failed write leaves none.
    PendingFile files[] = {WriteTextPending(ref_path, std::string(ref.jpeg.begin(), ref.jpeg.end())),
                           WriteTextPending(output, std::string(cap.jpeg.begin(), cap.jpeg.end())),
                           WriteTextPending(truth_path, t.dump(2) + "\n")};
    for (PendingFile& f : files) f.Commit();
    Info(
        "lgtsim: modelled capture (wave optics, not a photograph) through S %+.2f C %+.2f x %g "
        "(%g on screen) at %.0f mm: M %.4f / %.4f -> %s, %s, %s\n",
        lens.sphere_D, lens.cylinder_D, frame_axis_deg, lens.axis_deg, lens.vertex_m * 1000,
        t["magnification_axis"].get<double>(), t["magnification_across"].get<double>(), output.c_str(),
        ref_path.c_str(), truth_path.c_str());
  }
};

}  // namespace

void AddCaptureCommand(CLI::App& app) {
  auto cmd = std::make_shared<CaptureCommand>();
  CLI::App* sub = app.add_subcommand("capture",
                                     "Model the paper's camera photographing a chart through a trial lens "
                                     "(S, C, axis) at a vertex distance: "
                                     "magnification 1/(1 - v P) per meridian, a wave-optics PSF per channel "
                                     "(700/510/440 nm) with the lens's "
                                     "effective and chromatic power, transmission, shot and read noise, "
                                     "8-bit sRGB, JPEG. Writes the capture, "
                                     "the no-lens reference and a truth JSON. A model, not a photograph.");
  sub->add_option("--chart", cmd->chart_path, "chart image (its layout JSON beside it is read when present)")
      ->required();
  sub->add_option("--layout", cmd->layout_path, "chart layout JSON (focal_px, distance_m)");
  sub->add_option("-o,--output", cmd->output, "capture, .jpg")->required();
  sub->add_option("--reference", cmd->reference, "no-lens reference, .jpg [default: <output>_reference.jpg]");
  sub->add_option("--truth", cmd->truth, "truth JSON [default: <output>_truth.json]");
  sub->add_option("--sphere", cmd->lens.sphere_D, "lens power along the axis, D (+ converging)")
      ->check(InRange(-kMaxPowerD, kMaxPowerD, "D"))
      ->capture_default_str();
  sub->add_option("--cylinder", cmd->lens.cylinder_D, "extra power along axis + 90, D")
      ->check(InRange(-kMaxPowerD, kMaxPowerD, "D"))
      ->capture_default_str();
  sub->add_option(
         "--axis", cmd->lens.axis_deg,
         "cylinder axis as marked on the trial frame, degrees 0..180 (ISO 8429: seen facing the camera; "
         "the camera's view has 180 - axis)")
      ->check(InRange(0, 180, "degrees"))
      ->capture_default_str();
  AddTrialLensOptions(sub, cmd->lens.vertex_m, cmd->lens.transmission);
  sub->add_option("--distance", cmd->distance_m, "chart distance, m [default: the layout's, else 7]")
      ->check(InRange(0.1, 100, "m"));
  sub->add_option("--focus", cmd->camera.focus_m, "camera focus distance, m")
      ->check(InRange(0.1, 1e9, "m"))
      ->capture_default_str();
  sub->add_option("--focal-px", cmd->camera.focal_px, "camera focal length, px [default: the layout's]")
      ->check(InRange(kMinFocalPx, kMaxFocalPx, "px"));
  AddCameraOptions(sub, cmd->camera);
  sub->add_flag("--no-chromatic", cmd->no_chromatic, "leave out the lens's chromatic power");
  sub->add_option("--seed", cmd->seed, "noise seed")->check(WholeInRange(0, kMaxSeed))->capture_default_str();
  sub->callback([cmd] { cmd->Run(); });
}

}  // namespace lgtsim::cli
