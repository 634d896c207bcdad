// lgtsim calibrate: fit a trial lens' vertex distance (from its magnification),
// transmission and dispersion from a reference and a capture of an eye chart.

#include <cmath>
#include <cstdio>
#include <memory>
#include <sstream>

#include "app/cli_options.h"
#include "app/messages.h"
#include "app/commands.h"
#include "calibration/jpeg_colour.h"
#include "calibration/lens_calibration.h"
#include "core/error.h"
#include "core/eye.h"
#include "core/image.h"
#include "core/text_io.h"

namespace lgtsim::cli {

namespace {

struct CalibrateCommand {
  std::string reference, capture, lens, layout, center, json, camera, jpeg_systematics = "auto";
  double vertex_guess_mm = 54, distance_m = 0, pupil_mm = 4.0, focal_px = 0, scale_tolerance_pct = 0.05;
  bool strict = false;

  void Run() const {
    RequireWritableTextPath(json);  // fail before the long fit, not after
    RequireDistinctFiles({{"--json", json}}, {{"--reference", reference},
                                              {"--capture", capture},
                                              {"--layout", layout},
                                              {"--camera", camera}});
    calibration::CalibrationOptions options;
    TrialLens l = ParseTrialLens(lens);
    Require(std::abs(l.sphere_D) <= kMaxPowerD && std::abs(l.cylinder_D) <= kMaxPowerD,
            "--lens '" + lens + "': sphere and cylinder must lie within -30..30 D (outside the physical range)");
    l.axis_deg = DisplayAxisFromClinical(l.axis_deg);  // ISO 8429 on the frame -> the camera's view
    if (!center.empty()) {
      std::string t = center;
      for (char& ch : t)
        if (ch == ',') ch = ' ';
      std::istringstream in(t);
      double x, y;
      std::string rest;
      Require(static_cast<bool>(in >> x >> y) && !(in >> rest), "--center wants X,Y in pixels, got '" + center + "'");
      options.center_px = cv::Point2d(x, y);
    }
    Require(vertex_guess_mm > 0 && vertex_guess_mm < 300, "--vertex-guess must be in (0, 300) mm");
    l.vertex_m = vertex_guess_mm / 1000;  // the nominal vertex distance starts the alignment
    if (!layout.empty()) options.layout = ReadChartLayout(layout);  // validate/chart.h
    if (!camera.empty()) options.camera = calibration::ReadCameraOptics(camera);  // OpenCV's camera model
    Require(std::isfinite(pupil_mm) && pupil_mm >= 0 && pupil_mm < 200, "--aperture-mm must be in [0, 200) mm");
    Require(std::isfinite(focal_px) && focal_px >= 0 && focal_px < 1e6, "--focal-px must be in [0, 1e6) px");
    options.camera_pupil_mm = pupil_mm;
    if (focal_px > 0) options.focal_px = focal_px;
    options.strict_blur = strict;
    Require(std::isfinite(scale_tolerance_pct) && scale_tolerance_pct >= 0 && scale_tolerance_pct < 10,
            "--camera-scale-tolerance must be in [0, 10) %");
    options.camera_scale_tolerance = scale_tolerance_pct / 100;
    if (distance_m != 0) {
      Require(std::isfinite(distance_m) && distance_m > 0.1, "--distance must be > 0.1 m");
      options.chart_distance_m = distance_m;
    }
    options.jpeg_systematics =
        jpeg_systematics == "on" || (jpeg_systematics == "auto" && (IsJpegPath(reference) || IsJpegPath(capture)));
    // A JPEG's chroma as coded (calibration/jpeg_colour.h): its YCbCr decoded
    // and turned into RGB without the RGB decoder's rounding, so nothing is
    // left to undo; other files through OpenImageIO (ReadColor).
    auto read = [](const std::string& path) {
      if (!IsJpegPath(path)) return ReadColor(path);
      ProbeImage(path);  // a missing or truncated file, an absurd size: the same message as elsewhere
      return calibration::ReadJpegExactColour(path);
    };
    const cv::Mat ref = read(reference), cap = read(capture);
    if (IsJpegPath(reference) && IsJpegPath(capture)) options.undo_jpeg_colour = false;
    const calibration::LensCalibration c = calibration::CalibrateCapture(ref, cap, l, options);
    nlohmann::json out = calibration::ToJson(c);
    // How each input's colour was decoded: "ycbcr" (ReadJpegExactColour) or "rgb".
    out["colour_decoding"] = {IsJpegPath(reference) ? "ycbcr" : "rgb", IsJpegPath(capture) ? "ycbcr" : "rgb"};
    WriteTextFile(json, out.dump(2) + "\n");  // core/text_io.h: atomic
    for (const std::string& w : c.warnings) std::fprintf(stderr, "lgtsim: warning: %s\n", w.c_str());
    const auto m = c.Magnification();
    Info(
                 "lgtsim: %d fiducials, rms %.3f px: magnification %.5f / %.5f, vertex distance %.2f +- %.2f mm, "
                 "gain %.4f %.4f %.4f%s -> %s\n",
                 c.fiducials_matched, c.rms_residual_px, m[0], m[1], c.vertex_distance_m.value * 1000,
                 c.vertex_distance_m.std * 1000, c.gain[0].value, c.gain[1].value, c.gain[2].value,
                 c.converged ? "" : " (NOT converged)", json.c_str());
  }
};

}  // namespace

void AddCalibrateCommand(CLI::App& app) {
  auto cmd = std::make_shared<CalibrateCommand>();
  CLI::App* sub = app.add_subcommand(
      "calibrate",
      "Fit a trial lens from photographs of an eye chart with dot fiducials taken without it (reference) and "
      "through it (capture): its magnification along and across its axis about the optical centre, hence its "
      "vertex distance for the nominal power (M = 1 / (1 - v P)), its transmission per channel from the white "
      "areas, and its dispersion (refractive index per channel, green fixed at mu_y = 1.5085). Writes JSON.");
  sub->add_option("--reference", cmd->reference, "photograph of the chart without the lens")->required();
  sub->add_option("--capture", cmd->capture, "photograph of the chart through the lens, same camera and size")
      ->required();
  sub->add_option("--lens", cmd->lens,
                  "nominal trial lens \"S C AXIS\" as in the paper's Table 2: sphere and cylinder in diopters, "
                  "optical sign (+ converges and magnifies, and makes the camera myopic by that much), axis as "
                  "marked on the trial frame (ISO 8429, seen facing the camera: the camera's view has 180 - axis); "
                  "power S along the axis, S + C across")
      ->required();
  sub->add_option("--layout", cmd->layout, "the chart's layout JSON (from lgtsim chart): fiducials and white patches");
  sub->add_option("--distance", cmd->distance_m,
                  "the chart's distance from the camera (m), in the magnification 1 / (1 - v P (1 - v / d)); "
                  "default the layout's distance_m");
  sub->add_option("--camera", cmd->camera,
                  "the camera's optics as cv::calibrateCamera fits them, in cv::FileStorage YAML/XML/JSON "
                  "(camera_matrix, distortion_coefficients): both photographs are undistorted with them first");
  sub->add_option("--aperture-mm", cmd->pupil_mm,
                  "the camera's aperture diameter (focal length / f-number) in mm, for the check of the measured "
                  "blur against the nominal lens's defocus; 0: no check")
      ->capture_default_str();
  sub->add_option("--focal-px", cmd->focal_px,
                  "the camera's focal length in the photographs' pixels (default the layout's focal_px)");
  sub->add_option("--camera-scale-tolerance", cmd->scale_tolerance_pct,
                  "how much (%) the camera's scale may have changed between the shots (focus, zoom, the camera "
                  "moved), where a spherical lens cannot tell it from its own magnification: it enters the vertex "
                  "distance's standard error (a cylinder's meridians fit it instead)")
      ->capture_default_str();
  sub->add_flag("--strict", cmd->strict,
                "refuse (exit 2) when the measured blur disagrees with the nominal lens's defocus, instead of warning");
  sub->add_option("--center", cmd->center, "optical centre X,Y in pixels (default: the image centre)");
  sub->add_option("--vertex-guess", cmd->vertex_guess_mm, "vertex distance (mm) that starts the alignment")
      ->capture_default_str();
  sub->add_option("--jpeg-systematics", cmd->jpeg_systematics,
                  "the inputs went through JPEG: undo the decoder's rounded colour conversion before centroiding "
                  "the dots, and add the codec's systematic errors to the standard errors: auto (when an input is "
                  ".jpg), on, off")
      ->check(CLI::IsMember({"auto", "on", "off"}))
      ->capture_default_str();
  sub->add_option("--json", cmd->json, "output JSON file")->required();
  sub->callback([cmd] { cmd->Run(); });
}

}  // namespace lgtsim::cli
