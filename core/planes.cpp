#include "core/planes.h"

#include <algorithm>
#include <cmath>

#include "core/error.h"
#include "core/image.h"

namespace lgtsim {

DepthPlanes::DepthPlanes(double d_near, double d_far, int count) {
  Require(count >= 1, "the number of planes must be >= 1, got " + std::to_string(count));
  Require(count <= 255, "at most 255 depth planes, got " + std::to_string(count));
  Require(std::isfinite(d_near) && std::isfinite(d_far) && d_near >= d_far && d_far > 0,
          "plane range must satisfy D_near >= D_far > 0");
  if (count == 1 || d_near == d_far) {
    diopters_.assign(1, 0.5 * (d_near + d_far));
    return;
  }
  for (int k = 0; k < count; ++k) diopters_.push_back(d_near - (d_near - d_far) * k / (count - 1));
}

DepthPlanes DepthPlanes::ForDepth(const cv::Mat& depth_m, int count) {
  double z_min, z_max;
  cv::minMaxLoc(depth_m, &z_min, &z_max);
  Require(z_min > 0 && std::isfinite(z_max), "depth must be finite and positive before planes are placed");
  // Diopters in double from the float depths, as IndexMap computes them.
  return DepthPlanes(1.0 / z_min, 1.0 / z_max, count);
}

int DepthPlanes::Nearest(double D) const {
  const int n = count();
  if (n == 1) return 0;
  const double step = (diopters_.front() - diopters_.back()) / (n - 1);
  const long k = std::lround((diopters_.front() - D) / step);
  return static_cast<int>(std::clamp<long>(k, 0, n - 1));
}

cv::Mat DepthPlanes::IndexMap(const cv::Mat& depth_m) const {
  Require(depth_m.type() == CV_32FC1, "the plane index map needs a float depth map");
  cv::Mat index(depth_m.size(), CV_8UC1);
  for (int y = 0; y < depth_m.rows; ++y) {
    const float* z = depth_m.ptr<float>(y);
    uchar* out = index.ptr<uchar>(y);
    for (int x = 0; x < depth_m.cols; ++x) out[x] = static_cast<uchar>(Nearest(1.0 / z[x]));
  }
  return index;
}

PlaneStack MakePlaneStack(const cv::Mat& depth_m, int plane_count) {
  Require(depth_m.type() == CV_32FC1 && !depth_m.empty(), "the plane stack needs a float depth map");
  DepthPlanes planes = DepthPlanes::ForDepth(depth_m, plane_count);
  cv::Mat index = planes.IndexMap(depth_m);
  return {std::move(planes), std::move(index)};
}

PlaneStack MakePlaneStack(const RgbdScene& scene, int plane_count) {
  return MakePlaneStack(scene.depth_m, plane_count);
}

void RequireStackOfSize(const PlaneStack& stack, cv::Size size, const std::string& what) {
  Require(stack.index.type() == CV_8UC1 && stack.index.isContinuous(),
          what + " needs a continuous one-byte plane index map");
  Require(stack.index.size() == size, what + ": the plane stack and the colour image differ in size");
}

cv::Mat ColorizePlaneIndex(const cv::Mat& index_map, int plane_count) {
  // 14 colours, plane 0 (nearest) to 13 (farthest), as sRGB bytes.
  static const unsigned char kPalette[14][3] = {
      {230, 25, 75},   {245, 130, 48}, {255, 225, 25},  {210, 245, 60}, {60, 180, 75},
      {70, 240, 240},  {0, 130, 200},  {0, 0, 128},     {145, 30, 180}, {240, 50, 230},
      {250, 190, 212}, {170, 110, 40}, {128, 128, 128}, {255, 255, 255}};
  cv::Mat out(index_map.size(), CV_32FC3);
  for (int y = 0; y < index_map.rows; ++y)
    for (int x = 0; x < index_map.cols; ++x) {
      const int k = index_map.at<uchar>(y, x);
      const double t = plane_count <= 1 ? 0.0 : 13.0 * k / (plane_count - 1);
      const int lo = std::clamp(static_cast<int>(std::floor(t)), 0, 13), hi = std::min(lo + 1, 13);
      const double f = t - lo;
      cv::Vec3f c;
      for (int ch = 0; ch < 3; ++ch)
        c[ch] = SrgbToLinear(static_cast<float>(((1 - f) * kPalette[lo][ch] + f * kPalette[hi][ch]) / 255.0));
      out.at<cv::Vec3f>(y, x) = c;
    }
  return out;
}

}  // namespace lgtsim
