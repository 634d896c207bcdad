#include "core/scene.h"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <numbers>
#include <sstream>
#include <tuple>
#include <vector>

#include "core/error.h"
#include "core/image.h"
#include "core/number_text.h"
#include "core/scene_values.h"

namespace lgtsim {
namespace {

bool Valid(float z) { return std::isfinite(z) && z > 0.0f; }

// The number `text` (the value of `key` in calibration `path`), or Error.
double CalibNumber(const std::string& text, const std::string& key, const std::string& path) {
  std::istringstream in(text);
  double v;
  std::string rest;
  RequireInput(static_cast<bool>(in >> v) && !(in >> rest) && std::isfinite(v),
               "calibration '" + path + "': " + key + " must be a number, got '" + text + "'");
  return v;
}

int CalibSize(double v, const std::string& key, const std::string& path) {
  RequireInput(
      v >= 0 && v <= 1e6 && v == std::floor(v),
      "calibration '" + path + "': " + key + " must be a whole number of pixels, got " + NumberText(v));
  return static_cast<int>(v);
}

}  // namespace

MiddleburyCalib ReadMiddleburyCalib(const std::string& path) {
  std::ifstream in(path);
  RequireInput(in.good(), "cannot read Middlebury calibration '" + path + "'");
  MiddleburyCalib c;
  bool have_cam0 = false, have_doffs = false, have_baseline = false;
  std::string line;
  while (std::getline(in, line)) {
    const auto eq = line.find('=');
    if (eq == std::string::npos) continue;
    const std::string key = line.substr(0, eq);
    std::string value = line.substr(eq + 1);
    if (key == "cam0") {
      for (char& ch : value)
        if (ch == '[' || ch == ']' || ch == ';') ch = ' ';
      std::istringstream v(value);
      double k[9];
      for (double& x : k) v >> x;
      RequireInput(!v.fail() && std::isfinite(k[0]) && std::isfinite(k[2]) && std::isfinite(k[5]),
                   "calibration '" + path + "': cannot parse cam0");
      c.focal_px = k[0];
      c.cx = k[2];
      c.cy = k[5];
      have_cam0 = true;
    } else if (key == "doffs") {
      c.doffs = CalibNumber(value, key, path);
      have_doffs = true;
    } else if (key == "baseline") {
      c.baseline_mm = CalibNumber(value, key, path);
      have_baseline = true;
    } else if (key == "width") {
      c.width = CalibSize(CalibNumber(value, key, path), key, path);
    } else if (key == "height") {
      c.height = CalibSize(CalibNumber(value, key, path), key, path);
    }
  }
  RequireInput(have_cam0 && have_doffs && have_baseline,
               "calibration '" + path + "' lacks cam0, doffs or baseline");
  RequireInput(c.focal_px > 0 && c.baseline_mm > 0,
               "calibration '" + path + "': focal length and baseline must be positive");
  return c;
}

int FillInvalidDepth(cv::Mat& depth) {
  CV_Assert(depth.type() == CV_32FC1);
  const cv::Mat original = depth.clone();
  int invalid = 0;
  for (int y = 0; y < depth.rows; ++y)
    for (int x = 0; x < depth.cols; ++x) invalid += !Valid(original.at<float>(y, x));
  RequireInput(invalid < static_cast<int>(depth.total()), "depth map has no valid pixel");
  // 1. Along the row (the stereo baseline), a hole is usually the background
  //    seen by one camera only: take the farther of the nearest valid depths
  //    to its left and right. 2. A row with no valid pixel: the same along the
  //    column. 3. Anything left: grow the farthest valid neighbour inward.
  auto scan = [&](int n, auto at) {
    std::vector<float> left(n), right(n);
    float last = 0;
    for (int i = 0; i < n; ++i) left[i] = last = Valid(at(i)) ? at(i) : last;
    last = 0;
    for (int i = n - 1; i >= 0; --i) right[i] = last = Valid(at(i)) ? at(i) : last;
    return std::pair{left, right};
  };
  cv::Mat filled = original.clone();
  for (int y = 0; y < depth.rows; ++y) {
    auto [l, r] = scan(depth.cols, [&](int x) { return original.at<float>(y, x); });
    for (int x = 0; x < depth.cols; ++x)
      if (!Valid(original.at<float>(y, x))) filled.at<float>(y, x) = std::max(l[x], r[x]);
  }
  for (int x = 0; x < depth.cols; ++x) {
    auto [u, d] = scan(depth.rows, [&](int y) { return filled.at<float>(y, x); });
    for (int y = 0; y < depth.rows; ++y)
      if (!Valid(filled.at<float>(y, x))) filled.at<float>(y, x) = std::max(u[y], d[y]);
  }
  const cv::Mat kernel = cv::getStructuringElement(cv::MORPH_RECT, {3, 3});
  for (;;) {
    int left = 0;
    cv::Mat grown;
    cv::dilate(filled, grown, kernel);
    for (int y = 0; y < depth.rows; ++y)
      for (int x = 0; x < depth.cols; ++x)
        if (!Valid(filled.at<float>(y, x))) {
          filled.at<float>(y, x) = grown.at<float>(y, x);
          left += !Valid(grown.at<float>(y, x));
        }
    if (left == 0) break;
  }
  depth = filled;
  return invalid;
}

int PrepareDepth(cv::Mat& depth, const SceneOptions& options, const std::string& what) {
  Require(std::isfinite(options.depth_scale) && options.depth_scale >= kMinDepthScale &&
              options.depth_scale <= kMaxDepthScale,
          "depth scale must be in " + NumberText(kMinDepthScale) + ".." + NumberText(kMaxDepthScale) +
              ", got " + NumberText(options.depth_scale));
  depth *= options.depth_scale;
  int bad = 0;
  for (int y = 0; y < depth.rows; ++y)
    for (int x = 0; x < depth.cols; ++x) bad += !Valid(depth.at<float>(y, x));
  RequireInput(bad < static_cast<int>(depth.total()), what + " has no valid depth pixel");
  // Plausibility: a map in the wrong units (metres read as millimetres puts
  // the scene at 500 D) or a wrong scale would otherwise render a blur of
  // thousands of pixels without a word. (A far scene is legitimate: a depth
  // scale of 1000 puts Motorcycle at infinity.)
  double nearest = std::numeric_limits<double>::infinity();
  for (int y = 0; y < depth.rows; ++y)
    for (int x = 0; x < depth.cols; ++x)
      if (Valid(depth.at<float>(y, x))) nearest = std::min(nearest, double(depth.at<float>(y, x)));
  Require(nearest >= kMinDepthM, what + ": the nearest depth is " + NumberText(nearest) + " m (" +
                                     NumberText(1 / nearest) + " D), nearer than " + NumberText(kMinDepthM) +
                                     " m (" + NumberText(1 / kMinDepthM) +
                                     " D): are the depth units or the depth scale wrong?");
  if (bad == 0) return 0;
  Require(
      options.invalid == InvalidDepth::kFill,
      what + " has " + std::to_string(bad) +
          " pixels of unknown depth (NaN, inf or <= 0), and the options refuse them rather than fill them");
  return FillInvalidDepth(depth);
}

RgbdScene MakeScene(cv::Mat color, cv::Mat depth, double focal_px, const SceneOptions& options) {
  Require(color.type() == CV_32FC3, "colour must be a 3-channel float image");
  Require(depth.type() == CV_32FC1, "depth must be a 1-channel float image");
  Require(color.size() == depth.size(),
          "colour (" + std::to_string(color.cols) + "x" + std::to_string(color.rows) + ") and depth (" +
              std::to_string(depth.cols) + "x" + std::to_string(depth.rows) + ") differ in size");
  Require(std::isfinite(focal_px) && focal_px > 0,
          "focal length must be positive, got " + NumberText(focal_px));
  RgbdScene s;
  s.color = color;
  s.depth_m = depth.clone();
  s.focal_px = focal_px;
  s.filled_pixels = PrepareDepth(s.depth_m, options, "depth map");
  return s;
}

RgbdScene LoadMiddlebury(const std::string& dir, const SceneOptions& options) {
  namespace fs = std::filesystem;
  RequireInput(fs::is_directory(dir), "scene folder '" + dir + "' does not exist");
  const MiddleburyCalib calib = ReadMiddleburyCalib((fs::path(dir) / "calib.txt").string());
  cv::Mat color = ReadColor((fs::path(dir) / "im0.png").string());
  // OpenImageIO returns PFM rows top to bottom (it undoes the bottom-to-top
  // storage), so rows already match im0.png; the loader test checks this.
  cv::Mat disp = ReadRaw((fs::path(dir) / "disp0.pfm").string());
  RequireInput(disp.channels() == 1, "disp0.pfm must have one channel");
  RequireInput(disp.size() == color.size(), "im0.png and disp0.pfm differ in size");
  cv::Mat depth(disp.size(), CV_32FC1);
  for (int y = 0; y < disp.rows; ++y)
    for (int x = 0; x < disp.cols; ++x) {
      const double d = disp.at<float>(y, x);
      // Z_mm = baseline * f / (d + doffs); d = inf (or NaN) is unknown.
      const double z_m = std::isfinite(d) ? calib.baseline_mm * calib.focal_px / (d + calib.doffs) / 1000.0
                                          : std::numeric_limits<double>::infinity();
      depth.at<float>(y, x) = static_cast<float>(z_m);
    }
  RgbdScene s;
  s.color = color;
  s.depth_m = depth;
  s.focal_px = calib.focal_px;
  s.filled_pixels = PrepareDepth(s.depth_m, options, "scene '" + dir + "'");
  return s;
}

double FocalFromHfov(int width, double hfov_deg) {
  Require(std::isfinite(hfov_deg) && hfov_deg > 0 && hfov_deg < 180,
          "horizontal field of view must be in (0, 180) degrees, got " + NumberText(hfov_deg));
  return (width / 2.0) / std::tan(hfov_deg * std::numbers::pi / 360.0);
}

const char* Name(DepthKind kind) {
  switch (kind) {
    case DepthKind::kMetric: return "metric";
    case DepthKind::kDisparity: return "disparity";
    case DepthKind::kInverse: return "inverse";
    case DepthKind::kDiopters: return "diopters";
  }
  return "?";
}

DepthKind ParseDepthKind(const std::string& text) {
  for (DepthKind k : {DepthKind::kMetric, DepthKind::kDisparity, DepthKind::kInverse, DepthKind::kDiopters})
    if (text == Name(k)) return k;
  throw Error("unknown depth kind '" + text + "': expected metric, disparity, inverse or diopters");
}

std::pair<double, double> InverseDepthThroughAnchors(const cv::Mat& values,
                                                     const std::vector<DepthAnchor>& anchors,
                                                     const std::string& what) {
  Require(anchors.size() == 2, what + ": an inverse depth map is fitted through exactly two anchors, got " +
                                   std::to_string(anchors.size()));
  double v[2], inv[2];
  for (int i = 0; i < 2; ++i) {
    const DepthAnchor& a = anchors[i];
    const std::string name = "anchor " + std::to_string(a.x) + "," + std::to_string(a.y);
    Require(a.x >= 0 && a.y >= 0 && a.x < values.cols && a.y < values.rows,
            what + ": " + name + " lies outside the " + std::to_string(values.cols) + "x" +
                std::to_string(values.rows) + " map");
    Require(std::isfinite(a.depth_m) && a.depth_m > 0, what + ": " + name + ": the distance must be > 0 m");
    v[i] = values.at<float>(a.y, a.x);
    Require(std::isfinite(v[i]), what + ": " + name + " has no value (" + NumberText(v[i]) + ")");
    inv[i] = 1 / a.depth_m;
  }
  Require(v[0] != v[1], what + ": the two anchors hold the same value " + NumberText(v[0]) +
                            ": no scale and shift pass through both; choose pixels at different distances");
  const double scale = (inv[0] - inv[1]) / (v[0] - v[1]);
  return {scale, inv[0] - scale * v[0]};
}

cv::Mat DepthFromValues(const cv::Mat& values, const DepthEncoding& e, const std::string& what) {
  CV_Assert(values.type() == CV_32FC1);
  constexpr float kUnknown = std::numeric_limits<float>::infinity();
  double scale = 0, shift = 0;
  if (e.kind == DepthKind::kInverse) {
    Require(e.scale.has_value() == e.shift.has_value(),
            what + ": give the inverse map's scale and shift together");
    Require(e.scale.has_value() != !e.anchors.empty(),
            what + ": an inverse depth map needs either a scale and shift or two anchors of known distance");
    if (e.scale) {
      scale = *e.scale;
      shift = *e.shift;
      Require(std::isfinite(scale) && std::isfinite(shift) && scale != 0,
              what + ": the inverse map's scale must be finite and non-zero, and its shift finite");
    } else {
      std::tie(scale, shift) = InverseDepthThroughAnchors(values, e.anchors, what);
    }
  } else {
    Require(!e.scale && !e.shift && e.anchors.empty(),
            what + ": a scale, shift or anchors apply to an inverse map only");
  }
  Require(!e.units || e.kind == DepthKind::kMetric, what + ": depth units apply to a metric depth map only");
  if (e.kind == DepthKind::kDisparity)
    Require(std::isfinite(e.baseline_mm) && e.baseline_mm > 0 && std::isfinite(e.disparity_focal_px) &&
                e.disparity_focal_px > 0 && std::isfinite(e.doffs_px),
            what + ": a disparity map needs a baseline > 0 mm, a focal length > 0 px and a finite doffs");
  const double metric = e.units == DepthUnits::kMillimetres ? 1e-3 : 1.0;
  cv::Mat depth(values.size(), CV_32FC1);
  for (int y = 0; y < values.rows; ++y) {
    const float* in = values.ptr<float>(y);
    float* out = depth.ptr<float>(y);
    for (int x = 0; x < values.cols; ++x) {
      const double v = in[x];
      double z = kUnknown;
      switch (e.kind) {
        case DepthKind::kMetric: z = v * metric; break;
        // The Middlebury formula, as LoadMiddlebury evaluates it (same rounding).
        case DepthKind::kDisparity:
          z = std::isfinite(v) ? e.baseline_mm * e.disparity_focal_px / (v + e.doffs_px) / 1000.0 : kUnknown;
          break;
        case DepthKind::kInverse: z = 1 / (scale * v + shift); break;
        case DepthKind::kDiopters: z = 1 / v; break;
      }
      out[x] = std::isfinite(z) && z > 0 ? static_cast<float>(z) : kUnknown;
    }
  }
  return depth;
}

double ResolveFocalPx(const FocalSpec& f, int width) {
  const bool view = f.view_distance_m.has_value() || f.pixel_pitch_mm.has_value();
  const int ways = f.focal_px.has_value() + f.hfov_deg.has_value() + view + f.pixels_per_degree.has_value();
  Require(
      ways == 1,
      "give exactly one focal length: in pixels, a horizontal field of view, a viewing distance with a pixel "
      "pitch, or pixels per degree");
  double focal = 0;
  if (f.focal_px) focal = *f.focal_px;
  if (f.hfov_deg) focal = FocalFromHfov(width, *f.hfov_deg);
  if (view) {
    Require(f.view_distance_m && f.pixel_pitch_mm,
            "a viewing distance needs a pixel pitch, and a pitch a distance");
    Require(std::isfinite(*f.view_distance_m) && *f.view_distance_m > 0 && std::isfinite(*f.pixel_pitch_mm) &&
                *f.pixel_pitch_mm > 0,
            "the viewing distance and the pixel pitch must be > 0");
    focal = *f.view_distance_m / (*f.pixel_pitch_mm * 1e-3);
  }
  if (f.pixels_per_degree) focal = *f.pixels_per_degree * 180 / std::numbers::pi;
  Require(std::isfinite(focal) && focal > 0, "focal length must be positive, got " + NumberText(focal));
  return focal;
}

RgbdScene LoadRgbd(const RgbdFiles& f, const SceneOptions& options) { return LoadRgbd(f, options, nullptr); }

RgbdScene LoadRgbd(const RgbdFiles& f, const SceneOptions& options, SceneNotes* notes) {
  cv::Mat color = ReadColor(f.color_path);
  const double focal = ResolveFocalPx(f.focal, color.cols);
  if (f.depth_path.empty()) {
    Require(f.flat_distance_m.has_value(), "a colour image needs a depth map or a single distance");
    Require(!f.depth.stated() && !f.depth.scale && f.depth.anchors.empty(),
            "a flat image at a single distance takes no depth kind, units, scale or anchors");
    Require(std::isfinite(*f.flat_distance_m) && *f.flat_distance_m > 0,
            "the distance must be > 0 m, got " + NumberText(*f.flat_distance_m));
    return MakeScene(color, cv::Mat(color.size(), CV_32FC1, cv::Scalar(*f.flat_distance_m)), focal, options);
  }
  Require(!f.flat_distance_m, "give a depth map or a single distance, not both");
  const ImageFileInfo info = ProbeImage(f.depth_path);
  // An integer file holds numbers in no known unit: an 8-bit PNG is as likely a
  // picture of depth as depth, a 16-bit one millimetres or disparity x 256.
  Require(info.is_float || f.depth.stated(),
          "depth map '" + f.depth_path + "' has " + std::to_string(info.bits) + "-bit samples" +
              " (integers without units): state what they are with the depth units (m, mm) or "
              "the depth kind (disparity, inverse, diopters)");
  RequireInput(info.is_float || info.channels <= 2,
               "depth map '" + f.depth_path + "' is an integer image with " + std::to_string(info.channels) +
                   " channels: a depth map has one");
  // Integer files give the integers stored.
  cv::Mat raw = ReadRaw(f.depth_path, /*integer_values=*/true);
  cv::Mat values;
  if (raw.channels() == 1) {
    values = raw;
  } else {
    cv::extractChannel(raw, values, 0);
  }
  RequireInput(values.size() == color.size(),
               "colour (" + std::to_string(color.cols) + "x" + std::to_string(color.rows) + ") and depth (" +
                   std::to_string(values.cols) + "x" + std::to_string(values.rows) + ") differ in size");
  return MakeRgbd(color, values, f.depth, f.focal, options, "depth map '" + f.depth_path + "'", notes);
}

RgbdScene Upscale(const RgbdScene& s, int factor) {
  Require(factor >= 1 && factor <= 16, "upscale factor must be in 1..16");
  if (factor == 1) return s;
  RgbdScene out = s;
  const cv::Size size(s.width() * factor, s.height() * factor);
  cv::resize(s.color, out.color, size, 0, 0, cv::INTER_LINEAR);
  cv::resize(s.depth_m, out.depth_m, size, 0, 0, cv::INTER_NEAREST);
  out.focal_px = s.focal_px * factor;
  out.filled_pixels = s.filled_pixels * factor * factor;
  return out;
}

}  // namespace lgtsim
