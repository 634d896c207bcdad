// Depth planes (optics-model.md, "Depth planes"): NP planes evenly spaced in
// diopters from the nearest scene diopter D_near (plane 0) to the farthest
// D_far (plane NP - 1); each pixel belongs to the nearest plane in diopters.
// NP = 1, or a scene of one depth, is a single plane (at the midpoint of the
// dioptric range when NP = 1 but the scene spans several depths).
// PlaneIndexMap is what the tree and the ray tracer both read: one byte per
// pixel, so at most 255 planes.
#pragma once
#include <opencv2/core.hpp>
#include <vector>

namespace lgtsim {

class DepthPlanes {
 public:
  // Planes spanning [d_far, d_near] diopters.
  DepthPlanes(double d_near, double d_far, int count);
  // Planes spanning the scene's dioptric range.
  static DepthPlanes ForDepth(const cv::Mat& depth_m, int count);

  int count() const { return static_cast<int>(diopters_.size()); }
  double diopters(int k) const { return diopters_[k]; }
  const std::vector<double>& all_diopters() const { return diopters_; }
  // Index of the nearest plane to dioptric distance D.
  int Nearest(double diopters) const;
  // CV_8UC1 plane index per pixel.
  cv::Mat IndexMap(const cv::Mat& depth_m) const;

 private:
  std::vector<double> diopters_;  // plane 0 nearest (largest D)
};

// The plane-index map coloured like the paper's Table 1 (CV_32FC3, linear
// RGB): a fixed 14-colour palette from plane 0 (nearest) to 13, interpolated
// when there are more planes.
cv::Mat ColorizePlaneIndex(const cv::Mat& index_map, int plane_count);

}  // namespace lgtsim
