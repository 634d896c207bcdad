#include "app/calibrate_job.h"

#include <cmath>
#include <sstream>

#include "app/cli_options.h"
#include "calibration/jpeg_colour.h"
#include "core/error.h"
#include "core/eye.h"
#include "core/image.h"
#include "validate/chart.h"

namespace lgtsim::cli {

void AddCalibrateOptions(CLI::App* app, CalibrateArgs& a) {
  app->add_option("--reference", a.reference, "photograph of the chart without the lens")->required();
  app->add_option("--capture", a.capture, "photograph of the chart through the lens, same camera and size")
      ->required();
  app->add_option(
         "--lens", a.lens,
         "nominal trial lens \"S C AXIS\" as in the paper's Table 2: sphere and cylinder in diopters, "
         "optical sign (+ converges and magnifies, and makes the camera myopic by that much), axis as "
         "marked on the trial frame (ISO 8429, seen facing the camera: the camera's view has 180 - axis); "
         "power S along the axis, S + C across")
      ->required();
  app->add_option("--layout", a.layout,
                  "the chart's layout JSON (from lgtsim chart): fiducials and white patches");
  app->add_option("--distance", a.distance_m,
                  "the chart's distance from the camera (m), in the magnification 1 / (1 - v P (1 - v / d)); "
                  "default the layout's distance_m");
  app->add_option(
      "--camera", a.camera,
      "the camera's optics as cv::calibrateCamera fits them, in cv::FileStorage YAML/XML/JSON "
      "(camera_matrix, distortion_coefficients): both photographs are undistorted with them first");
  app->add_option(
         "--aperture-mm", a.pupil_mm,
         "the camera's aperture diameter (focal length / f-number) in mm, for the check of the measured "
         "blur against the nominal lens's defocus; 0: no check")
      ->capture_default_str();
  app->add_option("--focal-px", a.focal_px,
                  "the camera's focal length in the photographs' pixels (default the layout's focal_px)");
  app->add_option(
         "--camera-scale-tolerance", a.scale_tolerance_pct,
         "how much (%) the camera's scale may have changed between the shots (focus, zoom, the camera "
         "moved), where a spherical lens cannot tell it from its own magnification: it enters the vertex "
         "distance's standard error (a cylinder's meridians fit it instead)")
      ->capture_default_str();
  app->add_option(
      "--exposure-ratio", a.exposure_ratio,
      "the capture's exposure over the reference's (exposure time / f-number^2 x ISO), where the files' "
      "metadata do not state it: the gains are divided by it (default: from both files' EXIF, else 1)");
  app->add_option(
      "--tilt", a.tilt,
      "the trial lens's tilt DEG[,AXIS]: tilted by DEG degrees about the meridian AXIS (camera's view, "
      "default 0 "
      "= about the horizontal: pantoscopic tilt); the fit uses the tilted lens's powers (Martin's formulas)");
  app->add_flag(
      "--strict", a.strict,
      "refuse (exit 2) when the measured blur disagrees with the nominal lens's defocus, instead of warning");
  app->add_option("--center", a.center, "optical centre X,Y in pixels (default: the image centre)");
  app->add_option("--vertex-guess", a.vertex_guess_mm, "vertex distance (mm) that starts the alignment")
      ->capture_default_str();
  app->add_option(
         "--jpeg-systematics", a.jpeg_systematics,
         "the inputs went through JPEG: undo the decoder's rounded colour conversion before centroiding "
         "the dots, and add the codec's systematic errors to the standard errors: auto (when an input is "
         ".jpg), on, off")
      ->check(CLI::IsMember({"auto", "on", "off"}))
      ->capture_default_str();
}

calibration::LensCalibration RunCalibration(const CalibrateArgs& a) {
  calibration::CalibrationOptions options;
  TrialLens l = ParseTrialLens(a.lens);
  Require(
      std::abs(l.sphere_D) <= kMaxPowerD && std::abs(l.cylinder_D) <= kMaxPowerD,
      "--lens '" + a.lens + "': sphere and cylinder must lie within -30..30 D (outside the physical range)");
  l.axis_deg = DisplayAxisFromClinical(l.axis_deg);  // ISO 8429 on the frame -> the camera's view
  if (!a.center.empty()) {
    std::string t = a.center;
    for (char& ch : t)
      if (ch == ',') ch = ' ';
    std::istringstream in(t);
    double x, y;
    std::string rest;
    Require(static_cast<bool>(in >> x >> y) && !(in >> rest),
            "--center wants X,Y in pixels, got '" + a.center + "'");
    options.center_px = cv::Point2d(x, y);
  }
  Require(a.vertex_guess_mm > 0 && a.vertex_guess_mm < 300, "--vertex-guess must be in (0, 300) mm");
  l.vertex_m = a.vertex_guess_mm / 1000;  // the nominal vertex distance starts the alignment
  if (!a.layout.empty()) options.layout = ReadChartLayout(a.layout);                // validate/chart.h
  if (!a.camera.empty()) options.camera = calibration::ReadCameraOptics(a.camera);  // OpenCV's camera model
  Require(std::isfinite(a.pupil_mm) && a.pupil_mm >= 0 && a.pupil_mm < 200,
          "--aperture-mm must be in [0, 200) mm");
  Require(std::isfinite(a.focal_px) && a.focal_px >= 0 && a.focal_px < 1e6,
          "--focal-px must be in [0, 1e6) px");
  options.camera_pupil_mm = a.pupil_mm;
  if (a.focal_px > 0) options.focal_px = a.focal_px;
  options.strict_blur = a.strict;
  Require(std::isfinite(a.scale_tolerance_pct) && a.scale_tolerance_pct >= 0 && a.scale_tolerance_pct < 10,
          "--camera-scale-tolerance must be in [0, 10) %");
  options.camera_scale_tolerance = a.scale_tolerance_pct / 100;
  if (a.distance_m != 0) {
    Require(std::isfinite(a.distance_m) && a.distance_m > 0.1, "--distance must be > 0.1 m");
    options.chart_distance_m = a.distance_m;
  }
  if (a.exposure_ratio != 0) {
    Require(std::isfinite(a.exposure_ratio) && a.exposure_ratio > 0.01 && a.exposure_ratio < 100,
            "--exposure-ratio must be in (0.01, 100)");
    options.exposure_ratio = a.exposure_ratio;
  }
  if (!a.tilt.empty()) options.tilt = calibration::ParseLensTilt(a.tilt);
  options.jpeg_systematics =
      a.jpeg_systematics == "on" ||
      (a.jpeg_systematics == "auto" && (IsJpegPath(a.reference) || IsJpegPath(a.capture)));
  // A JPEG's chroma as coded (calibration/jpeg_colour.h): decoded from its
  // coefficients in floating point, so no decoder rounding is left to undo,
  // with its quantisation tables (the gains' JPEG term); other files through
  // OpenImageIO (ReadColor).
  auto read = [&options](const std::string& path, int which) {
    if (!IsJpegPath(path)) return ReadColor(path);
    ProbeImage(path);  // a missing or truncated file, an absurd size: the same message as elsewhere
    calibration::JpegDecoded d = calibration::ReadJpegExactColour(path);
    options.jpeg_quantisation[which] = d.quantisation;
    return d.linear;
  };
  const cv::Mat ref = read(a.reference, 0), cap = read(a.capture, 1);
  // Floating-point files (linear TIFF, OpenEXR) hold linear light: no tone curve to assume.
  options.linear_input = !IsJpegPath(a.reference) && !IsJpegPath(a.capture) &&
                         ProbeImage(a.reference).is_float && ProbeImage(a.capture).is_float;
  options.exposure = {calibration::ReadExposureSettings(a.reference),
                      calibration::ReadExposureSettings(a.capture)};
  if (IsJpegPath(a.reference) && IsJpegPath(a.capture)) options.undo_jpeg_colour = false;
  return calibration::CalibrateCapture(ref, cap, l, options);
}

nlohmann::json CalibrationJson(const CalibrateArgs& a, const calibration::LensCalibration& c) {
  nlohmann::json out = calibration::ToJson(c);
  // How each input's colour was decoded: "ycbcr" (ReadJpegExactColour: its coefficients) or "rgb".
  out["colour_decoding"] = {IsJpegPath(a.reference) ? "ycbcr" : "rgb",
                            IsJpegPath(a.capture) ? "ycbcr" : "rgb"};
  return out;
}

}  // namespace lgtsim::cli
