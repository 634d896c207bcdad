// The RGB-D scene every method renders (optics-model.md, "Scene"): a colour
// image in linear light, a depth map in metres (column i = x right, row j =
// y down, pixel centres at integers) and the pinhole focal length f_px that
// turns pixel offsets into angles (du, dv) / f_px.
//
// Two loaders: a Middlebury 2014 folder (im0.png, disp0.pfm, calib.txt; depth
// Z_mm = baseline * f / (d + doffs), PFM rows bottom to top, d = inf unknown)
// and a colour file plus a depth source: a file of metric depth (m or mm),
// disparity, relative inverse depth (MiDaS's convention, 1/Z = A * v + B, with
// A, B given or fitted through two pixels of known distance) or diopters, or
// one distance for a flat image; the focal length from f_px, the horizontal
// field of view, a viewing distance and pixel pitch, or pixels per degree.
// An integer depth file is refused unless its units or kind are stated.
// Unknown depth (NaN, inf, <= 0) is filled from the background side of the
// nearest depth edge (the farthest valid neighbour, grown inward) and
// counted, or refused. All errors throw lgtsim::Error.
#pragma once
#include <opencv2/core.hpp>
#include <optional>
#include <string>
#include <utility>
#include <vector>

namespace lgtsim {

struct RgbdScene {
  cv::Mat color;          // CV_32FC3, linear RGB
  cv::Mat depth_m;        // CV_32FC1, metres, all finite and > 0 after loading
  double focal_px = 0;    // pinhole focal length in pixels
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

// What the values v of a depth file are.
enum class DepthKind {
  kMetric,     // Z = v in `units` (metres unless stated)
  kDisparity,  // stereo disparity in px: Z_mm = baseline_mm * focal_px / (v + doffs) (Middlebury)
  kInverse,    // relative inverse depth (MiDaS, Depth Anything): 1/Z_m = scale * v + shift
  kDiopters,   // Z_m = 1 / v
};
const char* Name(DepthKind kind);
DepthKind ParseDepthKind(const std::string& text);  // metric, disparity, inverse, diopters

// A pixel (column x, row y) whose distance is known, to fit an inverse map.
struct DepthAnchor {
  int x = 0, y = 0;
  double depth_m = 0;
};

struct DepthEncoding {
  DepthKind kind = DepthKind::kMetric;
  std::optional<DepthUnits> units;  // metric only; unstated: metres for float files, refused for integer ones
  // Disparity: the stereo pair's baseline, focal length and the principal
  // points' offset (Middlebury's calib.txt: baseline, cam0[0], doffs).
  double baseline_mm = 0, disparity_focal_px = 0, doffs_px = 0;
  // Inverse: either scale and shift, or two anchors they are fitted through.
  std::optional<double> scale, shift;
  std::vector<DepthAnchor> anchors;
  // True when the file's meaning was stated (units, or a kind other than metric).
  bool stated() const { return units.has_value() || kind != DepthKind::kMetric; }
};

// The inverse map's scale and shift through two anchors of different values:
// 1/Z1 = A v1 + B, 1/Z2 = A v2 + B.
std::pair<double, double> InverseDepthThroughAnchors(const cv::Mat& values,
                                                     const std::vector<DepthAnchor>& anchors,
                                                     const std::string& what);

// Metres from stored values (CV_32FC1). A value the encoding cannot turn into
// a distance (NaN, inf, zero or negative disparity + doffs, 1/Z <= 0) becomes
// +inf: unknown, for PrepareDepth to fill or refuse.
cv::Mat DepthFromValues(const cv::Mat& values, const DepthEncoding& encoding, const std::string& what);

// The pinhole focal length, given in exactly one of four ways.
struct FocalSpec {
  std::optional<double> focal_px;
  std::optional<double> hfov_deg;  // f = (W / 2) / tan(hfov / 2)
  // An image shown on a display of this pixel pitch seen from this distance:
  // a pixel subtends pitch / distance radians, so f = distance / pitch.
  std::optional<double> view_distance_m, pixel_pitch_mm;
  // Pixels per degree at the image centre: f = ppd * 180 / pi.
  std::optional<double> pixels_per_degree;
};
double ResolveFocalPx(const FocalSpec& focal, int width);

struct RgbdFiles {
  std::string color_path, depth_path;  // depth_path empty: a flat image at flat_distance_m
  DepthEncoding depth;
  std::optional<double> flat_distance_m;
  FocalSpec focal;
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
RgbdScene MakeScene(cv::Mat color_linear, cv::Mat depth_m, double focal_px, const SceneOptions& options = {});

// The scene resampled by an integer factor (the paper's 1440x990 stand-in is
// Motorcycle x2): colour bilinear (in linear light), depth nearest (no depth
// invented across edges), f_px scaled by the factor, so angles are unchanged.
RgbdScene Upscale(const RgbdScene& scene, int factor);

}  // namespace lgtsim
