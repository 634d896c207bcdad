// Command-line options shared by the subcommands that take a scene and an
// eye (render, trace, bench, ...): one definition of each flag, its units and
// its default, so every command reads them the same way.
#pragma once
#include <CLI/CLI.hpp>
#include <optional>
#include <string>
#include <vector>

#include "core/eye.h"
#include "core/scene.h"
#include "core/spectacle_lens.h"
#include "lgt/render.h"

namespace lgtsim::cli {

struct SceneArgs {
  std::string scene_dir, color_path, depth_path, depth_units = "m", invalid_depth = "fill";
  std::optional<double> focal_px, hfov_deg;
  double depth_scale = 1.0;
  int upscale = 1;
};

struct EyeArgs {
  std::optional<double> sphere, cylinder, axis;
  std::string rx;
  std::string pupil = "4";  // mm, or "auto" (Watson & Yellott 2012 from --luminance)
  std::optional<double> luminance_cd_m2;
  double adapting_field_deg = 60;
  std::optional<double> focus_m, amplitude_D, age, accommodation_D;
  std::string zernike;      // OSA/ANSI Zernike file (second order simulated)
  std::string wearing;      // a worn correction "SPH CYL x AXIS"
  double vertex_mm = 12;    // its vertex distance (0: contact lens)
};

// What MakeEye decided about the eye and told the user on stderr, for the
// commands' stats and JSON.
struct EyeNotes {
  std::optional<AccommodationPlan> focus;            // --focus given
  std::optional<double> requested_accommodation_D;   // --accommodation given (before any clamp)
  bool accommodation_clamped = false;
  std::optional<double> auto_pupil_mm;               // --pupil auto
  std::optional<TrialLens> worn_lens;                // --wearing
  Refraction eye_error;                              // the eye without the worn lens
  std::vector<std::string> warnings;                 // as printed, without the "lgtsim: warning: " prefix
};

struct RenderArgs {
  std::string planes = "14", rays = "314";  // a count, or "auto"
  std::string mix = "linear", crop;
  std::string gather = "footprint", lattice = "auto", border = "clamp";  // AddGatherOptions
};

void AddSceneOptions(CLI::App* app, SceneArgs& a);
void AddEyeOptions(CLI::App* app, EyeArgs& a);
void AddRenderOptions(CLI::App* app, RenderArgs& a);
// --gather footprint|tree, --lattice N|auto, --border clamp|mirror|crop.
void AddGatherOptions(CLI::App* app, RenderArgs& a);
void AddThreadsOption(CLI::App* app, int& threads);

// Loads the scene and reports filled depth on stderr.
RgbdScene LoadScene(const SceneArgs& a);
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

// Limits TBB to `threads` (0 = all cores) for the life of the returned object.
struct ThreadLimit {
  explicit ThreadLimit(int threads);
  ~ThreadLimit();
  struct Impl;
  Impl* impl;
};

}  // namespace lgtsim::cli
