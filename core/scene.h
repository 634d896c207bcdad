// The RGB-D scene every method renders (optics-model.md, "Scene"): a colour
// image in linear light, a depth map in metres (column i = x right, row j =
// y down, pixel centres at integers) and the pinhole focal length f_px that
// turns pixel offsets into angles (du, dv) / f_px.
//
// Two loaders: a Middlebury 2014 folder (im0.png, disp0.pfm, calib.txt; depth
// Z_mm = baseline * f / (d + doffs), PFM rows bottom to top, d = inf unknown)
// and a colour file plus a depth file (EXR, PFM, TIFF, 16-bit PNG) in metres
// or millimetres with --focal-px or --hfov. Unknown depth (NaN, inf, <= 0) is
// filled from the background side of the nearest depth edge (the farthest
// valid neighbour, grown inward) and counted, or refused. All errors throw
// lgtsim::Error.
#pragma once
#include <opencv2/core.hpp>
#include <optional>
#include <string>

namespace lgtsim {

struct RgbdScene {
  cv::Mat color;        // CV_32FC3, linear RGB
  cv::Mat depth_m;      // CV_32FC1, metres, all finite and > 0 after loading
  double focal_px = 0;  // pinhole focal length in pixels
  int filled_pixels = 0;  // unknown-depth pixels that were filled
  int width() const { return color.cols; }
  int height() const { return color.rows; }
};

enum class InvalidDepth { kFill, kError };

// Physical limits of a scene (PrepareDepth refuses a map outside them): the
// nearest depth, after the scale, is at least kMinDepthM (1 cm is 100 D:
// nearer is the mark of metres read as millimetres), and the depth scale lies
// in [kMinDepthScale, kMaxDepthScale].
inline constexpr double kMinDepthM = 0.01;
inline constexpr double kMinDepthScale = 1e-3;
inline constexpr double kMaxDepthScale = 1e3;

struct SceneOptions {
  double depth_scale = 1.0;  // multiplies every depth
  InvalidDepth invalid = InvalidDepth::kFill;
};

// Middlebury 2014 calibration (calib.txt), the fields the model uses.
struct MiddleburyCalib {
  double focal_px = 0, cx = 0, cy = 0, doffs = 0, baseline_mm = 0;
  int width = 0, height = 0;
};
MiddleburyCalib ReadMiddleburyCalib(const std::string& path);

// Reads DIR/im0.png, DIR/disp0.pfm and DIR/calib.txt.
RgbdScene LoadMiddlebury(const std::string& dir, const SceneOptions& options = {});

enum class DepthUnits { kMetres, kMillimetres };
struct RgbdFiles {
  std::string color_path, depth_path;
  DepthUnits units = DepthUnits::kMetres;
  std::optional<double> focal_px;   // one of these two must be given
  std::optional<double> hfov_deg;
};
RgbdScene LoadRgbd(const RgbdFiles& files, const SceneOptions& options = {});

// Focal length from a horizontal field of view: f_px = (W / 2) / tan(hfov / 2).
double FocalFromHfov(int width, double hfov_deg);

// Validates a depth map in place: scales it, then fills (or refuses) unknown
// pixels. Returns the number filled. Throws when no pixel is valid.
int PrepareDepth(cv::Mat& depth_m, const SceneOptions& options, const std::string& what);

// Fills pixels that are not finite or <= 0 with the largest (farthest) valid
// depth among their 8 neighbours, repeatedly, until none is left. Returns the
// count filled; throws when the map has no valid pixel.
int FillInvalidDepth(cv::Mat& depth_m);

// Builds a scene from memory (tests, synthetic charts); checks sizes and depth.
RgbdScene MakeScene(cv::Mat color_linear, cv::Mat depth_m, double focal_px,
                    const SceneOptions& options = {});

// The scene resampled by an integer factor (the paper's 1440x990 stand-in is
// Motorcycle x2): colour bilinear (in linear light), depth nearest (no depth
// invented across edges), f_px scaled by the factor, so angles are unchanged.
RgbdScene Upscale(const RgbdScene& scene, int factor);

}  // namespace lgtsim
