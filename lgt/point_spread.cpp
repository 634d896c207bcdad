#include "lgt/point_spread.h"

#include <algorithm>
#include <cmath>

#include "core/error.h"
#include "lgt/light_gathering_tree.h"

namespace lgtsim {

int PointSpreadSize(const Eye& eye, double D, double focal_px) {
  const double blur = focal_px * eye.pupil_mm * 1e-3 *
                      std::max(std::abs(D - eye.PowerAlongAxis()), std::abs(D - eye.PowerAcrossAxis()));
  const int half = static_cast<int>(std::ceil(blur / 2)) + 4;
  return 2 * half + 1;
}

cv::Mat RenderPointSpread(const Eye& eye, const PupilGrid& grid, double D, double focal_px, int size) {
  Require(std::isfinite(D) && D > 0, "the point's dioptric distance must be > 0");
  if (size == 0) size = PointSpreadSize(eye, D, focal_px);
  Require(size >= 1 && size % 2 == 1 && size <= 8191, "the PSF image side must be odd and at most 8191 px");
  const DepthPlanes plane(D, D, 1);
  const LightGatheringTree tree = BuildTree(eye, grid, plane, focal_px);
  cv::Mat color = cv::Mat::zeros(size, size, CV_32FC3);
  color.at<cv::Vec3f>(size / 2, size / 2) = cv::Vec3f(1, 1, 1);
  const cv::Mat planes = cv::Mat::zeros(size, size, CV_8UC1);
  cv::Mat rgb = Gather(tree, color, planes);
  cv::Mat psf;
  cv::extractChannel(rgb, psf, 0);
  return psf;
}

}  // namespace lgtsim
