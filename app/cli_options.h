// Command-line options shared by the subcommands that take a scene and an
// eye (render, trace, bench, ...): one definition of each flag, its units and
// its default, so every command reads them the same way.
#pragma once
#include <CLI/CLI.hpp>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/eye.h"
#include "core/scene.h"
#include "core/scene_values.h"
#include "core/spectacle_lens.h"
#include "lgt/render.h"
#include "raytrace/plane_stack_tracer.h"
#include "view/parameters.h"

namespace lgtsim::cli {

struct SceneArgs {
  std::string scene_dir, color_path, depth_path, invalid_depth = "fill";
  std::string depth_kind = "metric", depth_units;  // units empty: not stated
  std::string calib_path, depth_scale_shift;       // Middlebury calib.txt; "A,B"
  std::vector<std::string> depth_anchors;          // "X,Y,METRES", twice
  std::optional<double> baseline_mm, doffs_px, flat_distance_m;
  std::optional<double> focal_px, hfov_deg, view_distance_m, pixel_pitch_mm, pixels_per_degree;
  double depth_scale = 1.0;
  int upscale = 1;
};
// The --color scene's depth source and focal length as the library takes them
// (core/scene.h), with --calib read; throws naming the flag at fault.
RgbdFiles MakeRgbdFiles(const SceneArgs& a);

// The eye's and the render model's fields (view/parameters.h), here as the CLI names them.
using lgtsim::EyeArgs;
using lgtsim::kMaxAccommodationD;
using lgtsim::kMaxPowerD;
using lgtsim::kMaxPupilMm;
using lgtsim::kMinFocusM;
using lgtsim::kMinPupilMm;
using lgtsim::RenderArgs;

// What MakeEye decided about the eye and told the user on stderr, for the
// commands' stats and JSON.
struct EyeNotes {
  std::optional<AccommodationPlan> focus;           // --focus given
  std::optional<double> requested_accommodation_D;  // --accommodation given (before any clamp)
  bool accommodation_clamped = false;
  std::optional<double> auto_pupil_mm;  // --pupil auto
  std::optional<TrialLens> worn_lens;   // --wearing
  Refraction eye_error;                 // the eye without the worn lens
  std::vector<std::string> warnings;    // as printed, without the "lgtsim: warning: " prefix
};

// What `trace` reads at each crossing (AddTraceModelOptions): the optics
// model's cell or the linearly interpolated images, and for the latter the
// default footprint gather's plane groups and spread match, so that trace
// and render can be given one model.
struct TraceModelArgs {
  std::string reconstruction = "nearest";  // or "linear"
  double plane_merge = 0;                  // --plane-merge PX (0: every plane on its own)
  bool match_spread = false;               // --match-spread
  std::string lattice = "auto";            // --lattice N|auto: the gather whose groups and match those take
};

// Ranges of the other command-line values (the eye's are in view/parameters.h).
inline constexpr double kMinFocalPx = 1, kMaxFocalPx = 1e6;
inline constexpr long long kMaxSeed = (1LL << 53) - 1;  // seeds: exact in JSON's doubles
inline constexpr int kMaxImageSide = 16384;             // images the commands draw (charts, PSFs)
// Work refused up front (RequireFeasible): more than an hour at the rate
// measured on the 2-core machine for Embree's stratified trace (15.5 Mrays/s,
// raytrace/plane_stack_tracer.h). The tree's gather needs no such limit: its
// cost follows the tree's nodes, which merge rays (10^6 rays on Motorcycle:
// 2631 nodes, 0.1 s), and --rays is bounded by kMaxPupilRays.
inline constexpr double kMaxRunSeconds = 3600;
inline constexpr double kTraceRaysPerSecond = 15e6;

// A CLI11 check that a number lies in [lo, hi]: the message names the value,
// the range and the unit ("--sphere: 1e+20 is outside -30..30 D").
CLI::Validator InRange(double lo, double hi, const std::string& unit);
// The same for whole numbers (no fraction, no sign beyond the range).
CLI::Validator WholeInRange(long long lo, long long hi, const std::string& unit = "");

// A number in [lo, hi], or "auto" (other text passes, for the option's own parser).
CLI::Validator NumberOrAuto(double lo, double hi, const std::string& unit);
// A count in [lo, hi], or "auto".
CLI::Validator CountOrAuto(long long lo, long long hi);

// Refuses an output that names one of the inputs, or another output (the same
// file by any path), before any work: writing it would destroy the input.
void RequireDistinctFiles(const std::vector<std::pair<std::string, std::string>>& outputs,
                          const std::vector<std::pair<std::string, std::string>>& inputs);

// Refuses, up front, work estimated to run for hours: `work` units at about
// `units_per_s` (a measured rate on 2 cores), limit `max_s` seconds; `what`
// says what was counted and `advice` what to lower.
void RequireFeasible(const std::string& what, double work, double units_per_s, double max_s,
                     const std::string& advice);

// Parses "X,Y,W,H" (pixels) and checks it against the image size (`flag`
// names the option in messages).
cv::Rect ParseCrop(const std::string& text, cv::Size image, const std::string& flag = "--crop");
// Parses "grid" / "stratified" and "packet16" / "single" / "filter"; throws on anything else.
PupilSampling ParsePupilSampling(const std::string& text);
TraceMethod ParseTraceMethod(const std::string& text);

// The flag --NAME for each field of a table (view/parameters.h), bound to
// `args`: checked by the field's FieldCheck, set by SetField.
template <class Args>
void AddFieldOptions(CLI::App* app, const std::vector<Field<Args>>& fields, Args& args);

void AddSceneOptions(CLI::App* app, SceneArgs& a);
void AddEyeOptions(CLI::App* app, EyeArgs& a);  // EyeFields()
// BudgetFields(), and ModelFields() but the gather's.
void AddRenderOptions(CLI::App* app, RenderArgs& a);
// ModelFields()' gather, lattice, plane-merge and border.
void AddGatherOptions(CLI::App* app, RenderArgs& a);
void AddThreadsOption(CLI::App* app, int& threads);
// trace's --reconstruction nearest|linear, --plane-merge PX, --match-spread.
void AddTraceModelOptions(CLI::App* app, TraceModelArgs& a);

// Loads the scene and reports on stderr filled depth, the scale and shift
// fitted through --depth-anchor, and the scene's warnings.
RgbdScene LoadScene(const SceneArgs& a, SceneNotes* notes = nullptr);
// The same from memory (Python's arrays): linear colour and the depth
// source's values, which the scene options say how to read.
RgbdScene SceneFromValues(const SceneArgs& a, cv::Mat color_linear, const cv::Mat& depth_values,
                          SceneNotes* notes = nullptr);
// The eye. Prints on stderr the accommodation used when a focus distance was
// given, and warnings: a target the eye cannot focus (with the defocus left
// there), a requested accommodation clamped by the amplitude, a pupil outside
// 2-8 mm. `notes`, when given, receives the same facts.
Eye MakeEye(const EyeArgs& a, EyeNotes* notes = nullptr);
// The scene as the eye sees it: through the worn lens when there is one
// (core/worn_lens.h: magnified per meridian, depths moved), else unchanged.
RgbdScene SceneForEye(const RgbdScene& scene, const EyeNotes& notes);
// `key value` lines for --stats (accommodation, target defocus, pupil).
std::string EyeNotesStats(const Eye& eye, const EyeNotes& notes);
// Resolves --planes/--rays (counts, or "auto": lgt/model_budget.h, which needs
// the eye and prints its choice on stderr).
RenderSettings MakeRenderSettings(const RenderArgs& a, const RgbdScene& scene, const Eye* eye = nullptr);

// The trace's plane model from the render's (planes, rays, mixing, window), so
// `trace` and Python's `trace` resolve --planes/--rays/--crop as `render` does.
void CopyPlaneModel(const RenderSettings& render, TraceSettings& trace);
// The reconstruction; throws when --plane-merge or --match-spread is given
// without --reconstruction linear (cheap: call it before loading the scene).
Reconstruction ParseTraceModel(const TraceModelArgs& a);
// The trace's model: the reconstruction and, for --plane-merge and
// --match-spread, the footprint gather's per-plane merge tolerances and
// crossing scales for this eye and plane stack, from the rays `render` builds
// (lgt/render.h's FootprintRaysFor, the lattice --lattice auto chooses).
void SetTraceModel(const TraceModelArgs& a, const Eye& eye, const DepthPlanes& planes, double focal_px,
                   TraceSettings& settings);

// Limits TBB to `threads` (0 = all cores) for the life of the returned object.
struct ThreadLimit {
  explicit ThreadLimit(int threads);
  ~ThreadLimit();
  struct Impl;
  std::unique_ptr<Impl> impl;
};

}  // namespace lgtsim::cli
