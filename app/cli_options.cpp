#include "app/cli_options.h"

#include "app/messages.h"
#include "view/cost_budget.h"

#include <charconv>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <sstream>

#include "core/error.h"
#include "core/number_text.h"
#include "core/pupil.h"
#include "core/pupil_model.h"
#include "core/threads.h"
#include "core/worn_lens.h"
#include "core/zernike.h"
#include "lgt/model_budget.h"

namespace lgtsim::cli {

namespace {
CLI::Validator Validator(const FieldCheck& check) {
  return CLI::Validator([check](std::string& text) { return check.Why(text); }, check.Description());
}
}  // namespace

CLI::Validator InRange(double lo, double hi, const std::string& unit) {
  return Validator(InRangeCheck(lo, hi, unit));
}
CLI::Validator WholeInRange(long long lo, long long hi, const std::string& unit) {
  return Validator(WholeRangeCheck(lo, hi, unit));
}
CLI::Validator NumberOrAuto(double lo, double hi, const std::string& unit) {
  return Validator(NumberOrAutoCheck(lo, hi, unit));
}
CLI::Validator CountOrAuto(long long lo, long long hi) { return Validator(CountOrAutoCheck(lo, hi)); }

template <class Args>
void AddFieldOptions(CLI::App* app, const std::vector<Field<Args>>& fields, Args& args) {
  for (const Field<Args>& f : fields) {
    auto set = [&f, &args](const CLI::results_t& r) {
      SetField(f, args, r.at(0));
      return true;
    };
    CLI::Option* o = app->add_option("--" + f.name, set, f.help, false,
                                     [&f, &args] { return FieldText(f, args).value_or(""); });
    o->type_name(std::holds_alternative<std::string Args::*>(f.member) ? "TEXT" : "FLOAT");
    o->type_size(1, 1);
    o->expected(1);
    o->check(Validator(f.check));
    o->group(f.group);
    if (f.show_default) o->capture_default_str();
  }
}
template void AddFieldOptions(CLI::App*, const std::vector<Field<EyeArgs>>&, EyeArgs&);
template void AddFieldOptions(CLI::App*, const std::vector<Field<RenderArgs>>&, RenderArgs&);

void RequireDistinctFiles(const std::vector<std::pair<std::string, std::string>>& outputs,
                          const std::vector<std::pair<std::string, std::string>>& inputs) {
  namespace fs = std::filesystem;
  auto same = [](const std::string& a, const std::string& b) {
    std::error_code ea, eb;
    if (fs::exists(a, ea) && fs::exists(b, eb)) return fs::equivalent(a, b, ea);
    const fs::path ca = fs::weakly_canonical(fs::absolute(a), ea),
                   cb = fs::weakly_canonical(fs::absolute(b), eb);
    return !ea && !eb ? ca == cb : fs::absolute(a).lexically_normal() == fs::absolute(b).lexically_normal();
  };
  // A scene folder stands for the files LoadMiddlebury reads from it.
  std::vector<std::pair<std::string, std::string>> files;
  for (const auto& [flag, path] : inputs) {
    if (flag != "--scene" || path.empty()) {
      files.push_back({flag, path});
      continue;
    }
    for (const char* name : {"im0.png", "disp0.pfm", "calib.txt"})
      files.push_back({"--scene's " + std::string(name), (fs::path(path) / name).string()});
  }
  for (size_t i = 0; i < outputs.size(); ++i) {
    const auto& [flag, path] = outputs[i];
    if (path.empty()) continue;
    for (const auto& [in_flag, in_path] : files)
      Require(in_path.empty() || !same(path, in_path),
              flag + " '" + path + "' names the input " + in_flag + " '" + in_path +
                  "': writing it would destroy the input; choose another output name");
    for (size_t j = 0; j < i; ++j)
      Require(outputs[j].second.empty() || !same(path, outputs[j].second),
              flag + " '" + path + "' and " + outputs[j].first + " '" + outputs[j].second +
                  "' name the same file; give them different names");
  }
}

void RequireFeasible(const std::string& what, double work, double units_per_s, double max_s,
                     const std::string& advice) {
  const double seconds = work / units_per_s;
  if (seconds <= max_s) return;
  std::ostringstream m;
  m.precision(3);
  m << what << " would take about " << (seconds >= 7200 ? seconds / 3600 : seconds / 60)
    << (seconds >= 7200 ? " hours" : " minutes") << " at the measured " << units_per_s
    << " per second on 2 cores"
    << " (limit: " << max_s / 60 << " minutes); " << advice;
  throw Error(m.str());
}

cv::Rect ParseCrop(const std::string& text, cv::Size image, const std::string& flag) {
  long long v[4];
  char tail;
  Require(std::sscanf(text.c_str(), "%lld,%lld,%lld,%lld%c", &v[0], &v[1], &v[2], &v[3], &tail) == 4,
          flag + " '" + text + "': expected X,Y,W,H in pixels");
  const long long x = v[0], y = v[1], w = v[2], h = v[3];
  Require(w > 0 && h > 0, flag + " '" + text + "': width and height must be > 0");
  // 64-bit sums of values sscanf clamps to +-2^63: no overflow for any text.
  Require(x >= 0 && y >= 0 && w <= image.width && h <= image.height && x <= image.width - w &&
              y <= image.height - h,
          flag + " '" + text + "' lies outside the " + std::to_string(image.width) + "x" +
              std::to_string(image.height) + " image");
  return {static_cast<int>(x), static_cast<int>(y), static_cast<int>(w), static_cast<int>(h)};
}

PupilSampling ParsePupilSampling(const std::string& text) {
  if (text == "grid") return PupilSampling::kGrid;
  if (text == "stratified") return PupilSampling::kStratified;
  throw Error("unknown --sampling '" + text + "': expected grid or stratified");
}

TraceMethod ParseTraceMethod(const std::string& text) {
  if (text == "packet16") return TraceMethod::kPacket16;
  if (text == "single") return TraceMethod::kSingleRay;
  if (text == "filter") return TraceMethod::kFilterFunction;
  throw Error("unknown --method '" + text + "': expected packet16, single or filter");
}

void AddSceneOptions(CLI::App* app, SceneArgs& a) {
  app->add_option("--scene", a.scene_dir, "Middlebury 2014 scene folder (im0.png, disp0.pfm, calib.txt)")
      ->group("Scene");
  app->add_option("--color", a.color_path, "colour image (PNG/JPEG as sRGB, EXR/TIFF as linear)")
      ->group("Scene");
  app->add_option(
         "--depth", a.depth_path,
         "depth source (EXR, PFM, TIFF, PNG), same size as --color; what its values are: --depth-kind")
      ->group("Scene");
  app->add_option(
         "--depth-kind", a.depth_kind,
         "metric (distance, --depth-units), disparity (px: Z = baseline * f / (d + doffs), --calib or "
         "--baseline/--doffs), inverse (relative inverse depth as MiDaS/Depth Anything give it: 1/Z[m] = A * "
         "v + B, --depth-scale-shift A,B or two --depth-anchor), diopters (Z = 1/v)")
      ->check(CLI::IsMember({"metric", "disparity", "inverse", "diopters"}))
      ->capture_default_str()
      ->group("Scene");
  app->add_option(
         "--depth-units", a.depth_units,
         "units of a metric --depth [default: m for float files; integer files (8/16-bit PNG, TIFF) are "
         "refused unless units or a kind are given]")
      ->check(CLI::IsMember({"m", "mm"}))
      ->group("Scene");
  app->add_option("--calib", a.calib_path,
                  "disparity: a Middlebury calib.txt giving baseline, doffs and the focal length (cam0)")
      ->group("Scene");
  app->add_option("--baseline", a.baseline_mm, "disparity: stereo baseline in mm")
      ->check(InRange(1e-3, 1e6, "mm"))
      ->group("Scene");
  app->add_option("--doffs", a.doffs_px, "disparity: x-difference of the principal points in px [default: 0]")
      ->check(InRange(-1e6, 1e6, "px"))
      ->group("Scene");
  app->add_option("--depth-scale-shift", a.depth_scale_shift,
                  "inverse: A,B with 1/Z[m] = A * value + B (MiDaS's scale and shift, fitted elsewhere)")
      ->group("Scene");
  app->add_option(
         "--depth-anchor", a.depth_anchors,
         "inverse: X,Y,METRES, a pixel (column, row) at a known distance; give it twice, and A, B are "
         "fitted through the two")
      ->group("Scene");
  app->add_option("--distance", a.flat_distance_m, "a flat image at this distance in metres (no --depth)")
      ->check(InRange(kMinDepthM, 1e9, "m"))
      ->group("Scene");
  app->add_option("--focal-px", a.focal_px, "focal length in pixels for --color")
      ->check(InRange(kMinFocalPx, kMaxFocalPx, "px"))
      ->group("Scene");
  app->add_option("--hfov", a.hfov_deg, "horizontal field of view in degrees (instead of --focal-px)")
      ->check(InRange(0.1, 179, "degrees"))
      ->group("Scene");
  app->add_option(
         "--view-distance", a.view_distance_m,
         "the image seen on a display from this distance in metres, with --pixel-pitch: f_px = distance / "
         "pitch (instead of --focal-px)")
      ->check(InRange(0.01, 1e3, "m"))
      ->group("Scene");
  app->add_option("--pixel-pitch", a.pixel_pitch_mm, "the display's pixel pitch in mm, with --view-distance")
      ->check(InRange(1e-4, 100, "mm"))
      ->group("Scene");
  app->add_option("--ppd", a.pixels_per_degree,
                  "pixels per degree at the image centre: f_px = ppd * 180 / pi (instead of --focal-px)")
      ->check(InRange(0.01, 1e4, "px/degree"))
      ->group("Scene");
  app->add_option("--depth-scale", a.depth_scale, "multiply every depth by this factor")
      ->check(InRange(kMinDepthScale, kMaxDepthScale, ""))
      ->capture_default_str()
      ->group("Scene");
  app->add_option("--upscale", a.upscale,
                  "resample the scene by this integer factor (colour bilinear, depth nearest, f_px scaled); "
                  "2 makes Motorcycle 1482x1000, the paper's frame size")
      ->check(WholeInRange(1, 16))
      ->capture_default_str()
      ->group("Scene");
  app->add_option("--invalid-depth", a.invalid_depth,
                  "unknown depth (NaN, inf, <= 0): fill from the background side, or refuse")
      ->check(CLI::IsMember({"fill", "error"}))
      ->capture_default_str()
      ->group("Scene");
}

namespace {
// "A,B" or "X,Y,Z" as numbers; throws naming the flag.
std::vector<double> ParseNumbers(const std::string& text, size_t count, const std::string& flag,
                                 const std::string& form) {
  std::vector<double> v;
  std::stringstream in(text);
  std::string item;
  while (std::getline(in, item, ',')) {
    double x = 0;
    Require(CLI::detail::lexical_cast(item, x) && std::isfinite(x),
            flag + " '" + text + "': expected " + form);
    v.push_back(x);
  }
  Require(v.size() == count, flag + " '" + text + "': expected " + form);
  return v;
}
}  // namespace

RgbdFiles MakeRgbdFiles(const SceneArgs& a) {
  RgbdFiles f;
  f.color_path = a.color_path;
  f.depth_path = a.depth_path;
  f.flat_distance_m = a.flat_distance_m;
  Require(a.depth_path.empty() != !a.flat_distance_m,
          "give --depth FILE or --distance M (a flat image), one of them");
  DepthEncoding& e = f.depth;
  e.kind = ParseDepthKind(a.depth_kind);
  const bool metric = e.kind == DepthKind::kMetric, disparity = e.kind == DepthKind::kDisparity,
             inverse = e.kind == DepthKind::kInverse;
  Require(a.depth_units.empty() || metric, "--depth-units applies to --depth-kind metric only");
  if (!a.depth_units.empty())
    e.units = a.depth_units == "mm" ? DepthUnits::kMillimetres : DepthUnits::kMetres;
  Require(disparity || (a.calib_path.empty() && !a.baseline_mm && !a.doffs_px),
          "--calib, --baseline and --doffs apply to --depth-kind disparity only");
  Require(inverse || (a.depth_scale_shift.empty() && a.depth_anchors.empty()),
          "--depth-scale-shift and --depth-anchor apply to --depth-kind inverse only");
  f.focal = {a.focal_px, a.hfov_deg, a.view_distance_m, a.pixel_pitch_mm, a.pixels_per_degree};
  if (disparity) {
    Require(a.calib_path.empty() != !a.baseline_mm,
            "--depth-kind disparity needs --calib calib.txt, or --baseline MM (with --doffs PX, default 0)");
    if (!a.calib_path.empty()) {
      Require(!a.doffs_px, "--doffs comes from --calib; give one of them");
      const MiddleburyCalib c = ReadMiddleburyCalib(a.calib_path);
      e.baseline_mm = c.baseline_mm;
      e.doffs_px = c.doffs;
      e.disparity_focal_px = c.focal_px;
      const FocalSpec& g = f.focal;
      if (!g.focal_px && !g.hfov_deg && !g.view_distance_m && !g.pixel_pitch_mm && !g.pixels_per_degree)
        f.focal.focal_px = c.focal_px;  // the camera's own focal length
    } else {
      e.baseline_mm = *a.baseline_mm;
      e.doffs_px = a.doffs_px.value_or(0);
    }
  }
  if (inverse) {
    Require(
        a.depth_scale_shift.empty() != a.depth_anchors.empty(),
        "--depth-kind inverse needs --depth-scale-shift A,B or two --depth-anchor X,Y,METRES, one of them");
    if (!a.depth_scale_shift.empty()) {
      const std::vector<double> ab = ParseNumbers(a.depth_scale_shift, 2, "--depth-scale-shift", "A,B");
      e.scale = ab[0];
      e.shift = ab[1];
    }
    Require(a.depth_anchors.empty() || a.depth_anchors.size() == 2,
            "--depth-anchor is given twice (two pixels of known distance), got " +
                std::to_string(a.depth_anchors.size()));
    for (const std::string& text : a.depth_anchors) {
      const std::vector<double> v = ParseNumbers(text, 3, "--depth-anchor", "X,Y,METRES");
      Require(v[0] >= 0 && v[1] >= 0 && v[0] == std::floor(v[0]) && v[1] == std::floor(v[1]) && v[0] < 1e6 &&
                  v[1] < 1e6 && v[2] > 0,
              "--depth-anchor '" + text + "': X,Y are a pixel's column and row, METRES a distance > 0");
      e.anchors.push_back({static_cast<int>(v[0]), static_cast<int>(v[1]), v[2]});
    }
  }
  return f;
}

void AddEyeOptions(CLI::App* app, EyeArgs& a) { AddFieldOptions(app, EyeFields(), a); }

namespace {
bool IsGatherField(const std::string& name) {
  return name == "gather" || name == "lattice" || name == "plane-merge" || name == "border";
}
std::vector<Field<RenderArgs>> ModelFieldsWhere(bool gather) {
  std::vector<Field<RenderArgs>> out;
  for (const Field<RenderArgs>& f : ModelFields())
    if (IsGatherField(f.name) == gather) out.push_back(f);
  return out;
}
}  // namespace

void AddRenderOptions(CLI::App* app, RenderArgs& a) {
  static const std::vector<Field<RenderArgs>> plane_model = ModelFieldsWhere(false);
  AddFieldOptions(app, BudgetFields(), a);
  AddFieldOptions(app, plane_model, a);
}

void AddGatherOptions(CLI::App* app, RenderArgs& a) {
  static const std::vector<Field<RenderArgs>> gather = ModelFieldsWhere(true);
  AddFieldOptions(app, gather, a);
}

void AddTraceModelOptions(CLI::App* app, TraceModelArgs& a) {
  app->add_option(
         "--reconstruction", a.reconstruction,
         "nearest: each ray reads its cell (the tree's model, with Embree); linear: the images "
         "interpolated between pixel centres, the model the default footprint gather converges to (a "
         "plane walk, without Embree)")
      ->check(CLI::IsMember({"nearest", "linear"}))
      ->capture_default_str();
  app->add_option(
         "--plane-merge", a.plane_merge,
         "linear reconstruction: a ray sees consecutive planes through which its crossing moves by at "
         "most the tolerance 'render --plane-merge' gives each plane as one plane, that render's model "
         "(0-8; 0 = every plane on its own)")
      ->check(CLI::Range(0.0, 8.0))
      ->capture_default_str();
  app->add_flag(
      "--match-spread", a.match_spread,
      "linear reconstruction: on the planes where the footprint gather filters at full resolution, read "
      "each crossing moved towards the plane's centroid by the gather's spread match, so the "
      "interpolation's spread is not added to the blur's (the default render's model; with "
      "--plane-merge 0.5 the default render's model exactly)");
  app->add_option("--lattice", a.lattice,
                  "with --plane-merge or --match-spread: the pupil lattice radius (1-64) of the footprint "
                  "gather whose groups and spread match are traced, as 'render --lattice' (auto: render's "
                  "choice)")
      ->capture_default_str();
}

void AddThreadsOption(CLI::App* app, int& threads) {
  app->add_option("--threads", threads, "worker threads (0 = all cores); the output does not depend on it")
      ->check(WholeInRange(0, 1024))
      ->capture_default_str();
}

namespace {
SceneOptions OptionsOf(const SceneArgs& a) {
  SceneOptions o;
  o.depth_scale = a.depth_scale;
  o.invalid = a.invalid_depth == "error" ? InvalidDepth::kError : InvalidDepth::kFill;
  return o;
}

void RequireOneFocalLength(const FocalSpec& g) {
  Require(
      g.focal_px.has_value() + g.hfov_deg.has_value() + (g.view_distance_m || g.pixel_pitch_mm) +
              g.pixels_per_degree.has_value() ==
          1,
      "give exactly one of --focal-px, --hfov, --view-distance with --pixel-pitch, and --ppd for a --color "
      "scene");
  Require(!g.view_distance_m == !g.pixel_pitch_mm, "--view-distance and --pixel-pitch go together");
}

// Upscales, and tells on stderr what loading decided or doubts.
RgbdScene Finish(RgbdScene s, const SceneArgs& a, const SceneNotes& notes) {
  if (a.upscale != 1) s = Upscale(s, a.upscale);
  if (s.filled_pixels > 0)
    Info("lgtsim: filled %d pixels of unknown depth (%.1f %%) from the background side\n", s.filled_pixels,
         100.0 * s.filled_pixels / (s.width() * s.height()));
  if (notes.inverse_scale_shift)
    Info("lgtsim: --depth-anchor: 1/Z[m] = %.9g * value + %.9g through the two anchors\n",
         notes.inverse_scale_shift->first, notes.inverse_scale_shift->second);
  for (const std::string& w : notes.warnings)
    if (WarningsOnStderr()) std::fprintf(stderr, "lgtsim: warning: %s\n", w.c_str());
  return s;
}
}  // namespace

RgbdScene LoadScene(const SceneArgs& a, SceneNotes* notes_out) {
  const SceneOptions o = OptionsOf(a);
  SceneNotes notes;
  RgbdScene s;
  if (!a.scene_dir.empty()) {
    Require(a.color_path.empty() && a.depth_path.empty() && !a.flat_distance_m,
            "give either --scene or --color/--depth, not both");
    Require(a.depth_kind == "metric" && a.depth_units.empty() && a.calib_path.empty() && !a.baseline_mm &&
                !a.doffs_px && a.depth_scale_shift.empty() && a.depth_anchors.empty() && !a.focal_px &&
                !a.hfov_deg && !a.view_distance_m && !a.pixel_pitch_mm && !a.pixels_per_degree,
            "--scene reads its depth (disp0.pfm) and focal length (calib.txt) itself: the depth-source and "
            "focal-length options apply to --color");
    s = LoadMiddlebury(a.scene_dir, o);
  } else {
    Require(!a.color_path.empty() && (!a.depth_path.empty() || a.flat_distance_m),
            "give --scene DIR, or --color with --depth (or --distance for a flat image)");
    const RgbdFiles f = MakeRgbdFiles(a);
    RequireOneFocalLength(f.focal);
    s = LoadRgbd(f, o, &notes);
  }
  s = Finish(std::move(s), a, notes);
  if (notes_out) *notes_out = std::move(notes);
  return s;
}

RgbdScene SceneFromValues(const SceneArgs& a, cv::Mat color_linear, const cv::Mat& depth_values,
                          SceneNotes* notes_out) {
  Require(a.scene_dir.empty() && a.color_path.empty() && a.depth_path.empty() && !a.flat_distance_m,
          "a scene from arrays takes its colour and depth from them: no scene folder, colour or depth file, "
          "or distance");
  SceneArgs named = a;
  named.depth_path = "(array)";
  const RgbdFiles f = MakeRgbdFiles(named);
  RequireOneFocalLength(f.focal);
  SceneNotes notes;
  RgbdScene s =
      MakeRgbd(std::move(color_linear), depth_values, f.depth, f.focal, OptionsOf(a), "depth", &notes);
  s = Finish(std::move(s), a, notes);
  if (notes_out) *notes_out = std::move(notes);
  return s;
}

namespace {
double ParsePupil(const std::string& text) {
  try {
    size_t used = 0;
    const double mm = std::stod(text, &used);
    if (used == text.size()) return mm;
  } catch (const std::exception&) {
  }
  throw Error("--pupil must be a diameter in mm or 'auto', got '" + text + "'");
}

void Warn(EyeNotes& notes, const std::string& text) {
  if (WarningsOnStderr()) std::fprintf(stderr, "lgtsim: warning: %s\n", text.c_str());
  notes.warnings.push_back(text);
}

std::string Format(const char* fmt, double a, double b = 0, double c = 0, double d = 0) {
  char buf[400];
  std::snprintf(buf, sizeof buf, fmt, a, b, c, d);
  return buf;
}
void SetPupil(const EyeArgs& a, Eye& e, EyeNotes& notes) {
  if (a.pupil == "auto") {
    Require(a.luminance_cd_m2.has_value(), "--pupil auto needs --luminance CD_M2 (the adapting luminance)");
    PupilLight light;
    light.luminance_cd_m2 = *a.luminance_cd_m2;
    light.field_diameter_deg = a.adapting_field_deg;
    light.age_years = a.age;
    e.pupil_mm = WatsonYellottPupil(light);
    notes.auto_pupil_mm = e.pupil_mm;
    Info("lgtsim: --pupil auto: %.2f mm at %g cd/m^2 over a %g deg field, age %s (Watson & Yellott 2012)\n",
         e.pupil_mm, light.luminance_cd_m2, light.field_diameter_deg,
         a.age ? Format("%g", *a.age).c_str() : "28.58 (the formula's reference)");
    if (a.age && (*a.age < 20 || *a.age > 83))
      Warn(notes, Format("Watson & Yellott's age term was fitted on 20 to 83 years; age %g is extrapolated",
                         *a.age));
  } else {
    Require(!a.luminance_cd_m2, "--luminance is used only with --pupil auto");
    e.pupil_mm = ParsePupil(a.pupil);
  }
}

// --zernike: a preset's name or a file. Its second order over the simulated
// pupil gives the refraction, its higher orders the eye's wavefront. With
// --rx/--sphere (only when the stated second order is zero: a preset) the
// second order that rescaling brings out of the higher orders is added to
// theirs by power matrices: the same physical wavefront.
void ApplyZernike(const EyeArgs& a, Eye& e) {
  const std::optional<ZernikeWavefront> preset = ZernikePreset(a.zernike);
  const ZernikeWavefront measured = preset ? *preset : ReadZernikeFile(a.zernike);
  const double hoa_rms = HigherOrderRms(measured) + TiltRms(measured);
  Require(e.pupil_mm <= measured.pupil_mm || hoa_rms == 0,
          "--zernike: the pupil (" + Format("%.2f", e.pupil_mm) + " mm) is larger than the " +
              Format("%.2f", measured.pupil_mm) + " mm the higher orders were measured over");
  const ZernikeWavefront w =
      e.pupil_mm <= measured.pupil_mm ? RescaleZernike(measured, e.pupil_mm) : measured;
  const SphereCylinder rx = PrescriptionFromZernike(w), stated = PrescriptionFromZernike(measured);
  const bool second_order = stated.sphere_D != 0 || stated.cylinder_D != 0;
  const bool eye_given = !a.rx.empty() || a.sphere || a.cylinder || a.axis;
  Require(!(second_order && eye_given), "--zernike '" + a.zernike +
                                            "' has second-order terms: give them there or "
                                            "with --rx/--sphere/--cylinder/--axis, not both");
  Info("lgtsim: --zernike%s: over %.2f mm the second order is %+.3f %+.3f x %.1f (clinical)",
       preset ? (" " + a.zernike).c_str() : "", w.pupil_mm, rx.sphere_D, rx.cylinder_D, rx.axis_deg);
  if (HigherOrderRms(w) > 0) Info(", higher orders RMS %.4f um (in the rays)", HigherOrderRms(w));
  if (TiltRms(w) > 0) Info(", tilt RMS %.4f um (the image's shift)", TiltRms(w));
  Info("%s", eye_given ? ", added to the given refraction\n" : "\n");
  const Refraction from_zernike = FromPrescription(rx.sphere_D, rx.cylinder_D, rx.axis_deg);
  e.refraction =
      eye_given ? FromPowerMatrix(ToPowerMatrix(e.refraction) + ToPowerMatrix(from_zernike)) : from_zernike;
  e.higher_order = EyeHigherOrders(measured, e.pupil_mm);
}
}  // namespace

Eye MakeEye(const EyeArgs& a, EyeNotes* notes_out) {
  EyeNotes notes;
  Eye e;
  if (!a.rx.empty()) {
    Require(!a.sphere && !a.cylinder && !a.axis, "give --rx or --sphere/--cylinder/--axis, not both");
    e.refraction = ParsePrescription(a.rx);
    Require(std::abs(e.refraction.sphere_D) <= kMaxPowerD && std::abs(e.refraction.cylinder_D) <= kMaxPowerD,
            "--rx '" + a.rx + "': sphere and cylinder must lie within -" + NumberText(kMaxPowerD) + ".." +
                NumberText(kMaxPowerD) + " D");
  } else {
    e.refraction = {a.sphere.value_or(0), a.cylinder.value_or(0), a.axis.value_or(0)};
  }
  // The pupil first: a Zernike wavefront is rescaled to it.
  SetPupil(a, e, notes);
  if (!a.zernike.empty()) ApplyZernike(a, e);
  notes.eye_error = e.refraction;
  if (!a.wearing.empty()) {
    const TrialLens lens = WornLensFromPrescription(a.wearing, a.vertex_mm * 1e-3);
    for (const double F : {lens.PowerAlongAxis(), lens.PowerAcrossAxis()})
      Require(std::abs(F) <= kMaxPowerD, "--wearing '" + a.wearing + "': a meridian of " + NumberText(F) +
                                             " D; lens powers lie within -" + NumberText(kMaxPowerD) + ".." +
                                             NumberText(kMaxPowerD) + " D, as --sphere's");
    notes.worn_lens = lens;
    e.refraction = ResidualRefraction(notes.eye_error, lens);
    const double residual[] = {e.refraction.sphere_D, e.refraction.sphere_D + e.refraction.cylinder_D};
    for (const double r : residual)
      Require(std::abs(r) <= kMaxPowerD, "--wearing '" + a.wearing + "' leaves a residual error of " +
                                             NumberText(r) + " D along a meridian, beyond the -" +
                                             NumberText(kMaxPowerD) + ".." + NumberText(kMaxPowerD) +
                                             " D the renderer takes");
    const TrialLens full = FullCorrection(notes.eye_error, lens.vertex_m);
    Info(
        "lgtsim: wearing %s at %g mm: residual error %+.3f D, cylinder %+.3f D x %.1f deg on screen (paper "
        "sign); spectacle magnification %.4f along %.1f deg on screen, %.4f across; the full correction "
        "there is %s\n",
        PrescriptionText(lens).c_str(), a.vertex_mm, e.refraction.sphere_D, e.refraction.cylinder_D,
        e.refraction.axis_deg, SpectacleMagnification(lens.PowerAlongAxis(), lens.vertex_m), lens.axis_deg,
        SpectacleMagnification(lens.PowerAcrossAxis(), lens.vertex_m), PrescriptionText(full).c_str());
  } else {
    Require(a.vertex_mm == kDefaultVertexMm, "--vertex-mm is used only with --wearing");
  }
  Require(!(a.amplitude_D && a.age), "give --amplitude or --age, not both");
  Require(!(a.focus_m && a.accommodation_D), "give --focus or --accommodation, not both");
  double amplitude = -1;
  std::string amplitude_source;
  if (a.amplitude_D) {
    Require(std::isfinite(*a.amplitude_D) && *a.amplitude_D >= 0, "--amplitude must be >= 0 D");
    amplitude = *a.amplitude_D;
    amplitude_source = Format("--amplitude %.3f D", amplitude);
  }
  if (a.age) {
    amplitude = HofstetterAmplitude(*a.age);
    amplitude_source = Format("amplitude %.3f D at age %g (Hofstetter)", amplitude, *a.age);
  }
  if (a.focus_m) {
    Require(std::isfinite(*a.focus_m) && *a.focus_m > 0, "--focus must be a positive number of metres");
    const double target_D =
        notes.worn_lens ? RenderDiopters(1 / *a.focus_m, *notes.worn_lens) : 1 / *a.focus_m;
    const AccommodationPlan p = PlanAccommodationAt(e.refraction, target_D, amplitude);
    e.accommodation_D = p.accommodation_D;
    notes.focus = p;
    if (p.reached()) {
      Info("lgtsim: accommodation %.3f D to focus at %.3f m\n", e.accommodation_D, *a.focus_m);
    } else if (p.needed_D < 0) {
      // The target is beyond the relaxed eye's focus (least confusion at S + C/2).
      Warn(notes,
           Format("cannot focus at %.3f m: the relaxed eye focuses at %.3f D (%.3f m) and cannot relax "
                  "further; %.3f D of defocus remains at the target (accommodation 0 D)",
                  *a.focus_m, e.refraction.sphere_D + e.refraction.cylinder_D / 2,
                  1 / (e.refraction.sphere_D + e.refraction.cylinder_D / 2), -p.target_defocus_D));
    } else {
      Warn(notes, Format("cannot focus at %.3f m: it needs %.3f D of accommodation, beyond the ", *a.focus_m,
                         p.needed_D) +
                      amplitude_source +
                      Format("; %.3f D of defocus remains at the target (accommodation %.3f D)",
                             p.target_defocus_D, p.accommodation_D));
    }
  } else if (a.accommodation_D) {
    notes.requested_accommodation_D = *a.accommodation_D;
    e.accommodation_D = *a.accommodation_D;
    if (amplitude >= 0 && e.accommodation_D > amplitude) {
      e.accommodation_D = amplitude;
      notes.accommodation_clamped = true;
      Warn(notes, Format("--accommodation %.3f D is beyond the ", *a.accommodation_D) + amplitude_source +
                      Format("; using %.3f D", amplitude));
    }
  }
  ValidateEye(e);
  if (const std::string w = PupilRangeWarning(e.pupil_mm); !w.empty()) Warn(notes, w);
  if (notes_out) *notes_out = std::move(notes);
  return e;
}

RgbdScene SceneForEye(const RgbdScene& scene, const EyeNotes& notes) {
  return notes.worn_lens ? SceneThroughLens(scene, *notes.worn_lens) : scene;
}

std::string EyeNotesStats(const Eye& e, const EyeNotes& n) {
  std::string s = Format("pupil_mm %.4f\naccommodation_D %.6f\n", e.pupil_mm, e.accommodation_D);
  if (n.focus)
    s += Format(
        "focus_target_D %.6f\naccommodation_needed_D %.6f\ntarget_defocus_D %.6f\ntarget_reached %.0f\n",
        n.focus->target_D, n.focus->needed_D, n.focus->target_defocus_D, n.focus->reached() ? 1.0 : 0.0);
  if (n.requested_accommodation_D)
    s += Format("accommodation_requested_D %.6f\naccommodation_clamped %.0f\n", *n.requested_accommodation_D,
                n.accommodation_clamped ? 1.0 : 0.0);
  s += Format("warnings %.0f\n", static_cast<double>(n.warnings.size()));
  return s;
}

namespace {
int ParseCount(const std::string& text, const char* flag) {
  try {
    size_t used = 0;
    const int n = std::stoi(text, &used);
    if (used == text.size()) return n;
  } catch (const std::exception&) {
  }
  throw Error(std::string(flag) + " must be a whole number or 'auto', got '" + text + "'");
}

// --lattice N|auto (0 for auto), for render and trace alike.
int ParseLattice(const std::string& text) {
  if (text == "auto") return 0;
  const int n = ParseCount(text, "--lattice");
  Require(n >= 1 && n <= 64, "--lattice must be 1 to 64 cells or 'auto', got " + text);
  return n;
}
}  // namespace

void CopyPlaneModel(const RenderSettings& render, TraceSettings& trace) {
  static_cast<PlaneModelSettings&>(trace) = render;
}

Reconstruction ParseTraceModel(const TraceModelArgs& a) {
  Require(a.reconstruction == "nearest" || a.reconstruction == "linear",
          "unknown --reconstruction '" + a.reconstruction + "': expected nearest or linear");
  Require(std::isfinite(a.plane_merge) && a.plane_merge >= 0 && a.plane_merge <= 8,
          "--plane-merge must be 0 to 8 px, got " + std::to_string(a.plane_merge));
  const bool linear = a.reconstruction == "linear";
  Require(a.plane_merge == 0 || linear, "--plane-merge applies to --reconstruction linear");
  Require(!a.match_spread || linear, "--match-spread applies to --reconstruction linear");
  Require(a.lattice == "auto" || a.plane_merge > 0 || a.match_spread,
          "--lattice applies to the footprint gather's model: give --plane-merge or --match-spread");
  ParseLattice(a.lattice);
  return linear ? Reconstruction::kLinear : Reconstruction::kNearest;
}

void SetTraceModel(const TraceModelArgs& a, const Eye& eye, const DepthPlanes& planes, double focal_px,
                   TraceSettings& settings) {
  settings.reconstruction = ParseTraceModel(a);
  if (a.plane_merge == 0 && !a.match_spread) return;
  const FootprintRays rays = FootprintRaysFor(eye, planes, focal_px, ParseLattice(a.lattice), a.plane_merge);
  settings.plane_merge_px = PlaneMergeTolerances(rays);
  if (a.match_spread) settings.crossing_scale = rays.crossing_scale;
}

RenderSettings MakeRenderSettings(const RenderArgs& a, const RgbdScene& scene, const Eye* eye) {
  RenderSettings s;
  const bool auto_planes = a.planes == "auto", auto_rays = a.rays == "auto";
  if (auto_planes || auto_rays) {
    Require(eye != nullptr, "--planes auto / --rays auto are not available for this command");
    const ModelChoice c = ChooseModel(scene.depth_m, *eye, scene.focal_px);
    if (auto_planes) {
      s.planes = c.planes;
      Info("lgtsim: --planes auto: %d planes (%d occupied); the scene's range moves the blur by %.2f px\n",
           c.planes, c.occupied_planes, c.range_blur_px);
    }
    if (auto_rays) {
      s.rays = c.rays;
      Info("lgtsim: --rays auto: %d rays (grid radius %d) for a largest blur of %.2f px\n", c.rays,
           c.grid_radius, c.max_blur_px);
    }
  }
  if (!auto_planes) s.planes = ParseCount(a.planes, "--planes");
  if (!auto_rays) s.rays = ParseCount(a.rays, "--rays");
  Require(s.planes >= 1 && s.planes <= 255, "--planes must be in 1..255, got " + std::to_string(s.planes));
  Require(s.rays >= 1 && s.rays <= kMaxPupilRays,
          "--rays must be in 1.." + std::to_string(kMaxPupilRays) + ", got " + std::to_string(s.rays));
  s.mix_encoded = a.mix == "encoded";
  if (!a.crop.empty()) s.window = ParseCrop(a.crop, scene.color.size());
  s.model = a.gather == "tree" ? GatherModel::kTree : GatherModel::kFootprint;
  s.lattice_radius = ParseLattice(a.lattice);
  s.border = a.border == "mirror" ? BorderRule::kMirror : BorderRule::kClamp;
  s.plane_merge_px = a.plane_merge;
  if (eye != nullptr)  // before any work: the estimate and the budget (view/cost_budget.h)
    RequireWithinBudget("render", EstimateRender(s, scene, *eye), {a.max_seconds, a.max_memory_gb},
                        "lower --planes, --rays or --lattice, or render a --crop");
  return s;
}

struct ThreadLimit::Impl {
  bool limited = false;
};
ThreadLimit::ThreadLimit(int threads) {
  Require(threads >= 0, "--threads must be >= 0, got " + std::to_string(threads));  // before any allocation
  Require(threads <= kMaxThreads,
          "--threads must be at most " + std::to_string(kMaxThreads) + ", got " + std::to_string(threads));
  impl = std::make_unique<Impl>();
  if (threads > 0) SetThreadCount(threads);
  impl->limited = threads > 0;
}
ThreadLimit::~ThreadLimit() {
  if (impl && impl->limited) SetThreadCount(0);
}

}  // namespace lgtsim::cli
