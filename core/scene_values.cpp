#include "core/scene_values.h"

#include <OpenImageIO/imageio.h>

#include <algorithm>
#include <cmath>
#include <sstream>

#include "core/error.h"
#include "core/image.h"
#include "core/number_text.h"

namespace lgtsim {

namespace {
// The median of the finite depths (nth_element on a copy).
double MedianDepth(const cv::Mat& depth_m) {
  std::vector<float> v;
  v.reserve(depth_m.total());
  for (int y = 0; y < depth_m.rows; ++y)
    for (int x = 0; x < depth_m.cols; ++x)
      if (std::isfinite(depth_m.at<float>(y, x))) v.push_back(depth_m.at<float>(y, x));
  if (v.empty()) return 0;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}
}  // namespace

RgbdScene MakeRgbd(cv::Mat color, const cv::Mat& values, DepthEncoding e, const FocalSpec& focal_spec,
                   const SceneOptions& options, const std::string& what, SceneNotes* notes) {
  Require(values.type() == CV_32FC1, what + ": expected one channel of float values");
  Require(color.size() == values.size(),
          "colour (" + std::to_string(color.cols) + "x" + std::to_string(color.rows) + ") and depth (" +
              std::to_string(values.cols) + "x" + std::to_string(values.rows) + ") differ in size");
  const double focal = ResolveFocalPx(focal_spec, color.cols);
  if (e.kind == DepthKind::kDisparity && e.disparity_focal_px == 0) e.disparity_focal_px = focal;
  RgbdScene s = MakeScene(color, DepthFromValues(values, e, what), focal, options);
  if (!notes) return s;
  if (e.kind == DepthKind::kInverse && !e.anchors.empty())
    notes->inverse_scale_shift = InverseDepthThroughAnchors(values, e.anchors, what);
  // Plausibility of the units (metres read where millimetres were stored puts
  // an indoor scene kilometres away; nearer than 1 cm is refused by PrepareDepth).
  constexpr double kFarMedianM = 1000;
  if (const double median = MedianDepth(s.depth_m); e.kind == DepthKind::kMetric && median > kFarMedianM) {
    const bool mm = e.units == DepthUnits::kMillimetres;
    notes->warnings.push_back(
        what + ": the median depth is " + NumberText(median) + " m, over 1 km, with the values read as " +
        (mm ? "millimetres" : "metres") +
        (options.depth_scale != 1 ? " and a depth scale of " + NumberText(options.depth_scale) : "") +
        (mm ? "" : ": if they are millimetres, give the depth units as mm"));
  }
  return s;
}

cv::Mat DecodeIntegerColor(const cv::Mat& encoded) {
  Require(encoded.type() == CV_8UC3 || encoded.type() == CV_16UC3, "expected 8- or 16-bit RGB");
  const cv::Mat src = encoded.isContinuous() ? encoded : encoded.clone();
  cv::Mat scaled(src.size(), CV_32FC3);
  // OpenImageIO's own conversion, the one read_image applies to a file's integers.
  const OIIO::TypeDesc type = src.depth() == CV_8U ? OIIO::TypeDesc::UINT8 : OIIO::TypeDesc::UINT16;
  Require(OIIO::convert_pixel_values(type, src.data, OIIO::TypeDesc::FLOAT, scaled.ptr<float>(),
                                     static_cast<int>(src.total() * 3)),
          "could not convert the integer colour values");
  return SrgbToLinear(scaled);
}

}  // namespace lgtsim
