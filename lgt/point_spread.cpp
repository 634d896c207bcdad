#include "lgt/point_spread.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <vector>

#include "core/error.h"
#include "core/zernike.h"
#include "lgt/light_gathering_tree.h"

namespace lgtsim {

int PointSpreadSize(const Eye& eye, double D, double focal_px) {
  const double reach = MaxRayOffsetPx(eye, D, focal_px);  // the blur's radius, higher orders included
  // In double: an absurd eye's blur (1e20 px) must not overflow int; any size
  // past RenderPointSpread's limit reads as "too large".
  const double side = 2 * (std::ceil(reach) + 4) + 1;
  return std::isfinite(side) && side < 1e9 ? static_cast<int>(side) : 1'000'000'001;
}

namespace {

// A black one-plane scene of side `size` with one white pixel at its centre.
struct PointScene {
  cv::Mat color;
  PlaneStack stack;  // one plane at D, every pixel on it
};
PointScene MakePointScene(const Eye& eye, double D, double focal_px, int& size) {
  Require(std::isfinite(D) && D > 0, "the point's dioptric distance must be > 0");
  if (size == 0) size = PointSpreadSize(eye, D, focal_px);
  Require(size >= 1 && size % 2 == 1 && size <= 8191,
          "the PSF image side must be odd and at most 8191 px, got " + std::to_string(size) +
              (size > 8191 ? " (the blur is too large)" : ""));
  PointScene p{cv::Mat::zeros(size, size, CV_32FC3),
               {DepthPlanes(D, D, 1), cv::Mat::zeros(size, size, CV_8UC1)}};
  p.color.at<cv::Vec3f>(size / 2, size / 2) = cv::Vec3f(1, 1, 1);
  return p;
}

cv::Mat FirstChannel(const cv::Mat& rgb) {
  cv::Mat psf;
  cv::extractChannel(rgb, psf, 0);
  return psf;
}

}  // namespace

cv::Mat RenderPointSpread(const Eye& eye, const PupilGrid& grid, double D, double focal_px, int size) {
  const PointScene p = MakePointScene(eye, D, focal_px, size);
  const LightGatheringTree tree = BuildTree(eye, grid, p.stack.planes, focal_px);
  return FirstChannel(Gather(tree, p.color, p.stack));
}

cv::Mat RenderFootprintPointSpread(const Eye& eye, int n, double D, double focal_px, int size) {
  const DepthPlanes plane(D, D, 1);
  if (size == 0) {  // refuse a blur too large for any PSF image before tracing its footprints
    const int need = PointSpreadSize(eye, D, focal_px);
    Require(need <= 8191, "the PSF image side must be odd and at most 8191 px, got " + std::to_string(need) +
                              " (the blur is too large)");
  }
  if (n == 0)
    n = eye.higher_order && HasOrderAboveTwo(*eye.higher_order)
            ? kHigherOrderLattice
            : ChooseLattice(2 * MaxRayOffsetPx(eye, D, focal_px));
  const FootprintRays rays = MakeFootprintRays(eye, n, plane, focal_px);
  if (size == 0) size = std::max(PointSpreadSize(eye, D, focal_px), 2 * rays.reach_px() + 1);
  const PointScene p = MakePointScene(eye, D, focal_px, size);
  const PlanePyramid pyramid(p.color, p.stack, rays.max_level(), FootprintPad(rays));
  return FirstChannel(GatherFootprints(rays, p.color, p.stack, pyramid));
}

MomentEllipse MeasureMomentEllipse(const cv::Mat& psf) {
  std::vector<cv::Mat> channels;
  cv::split(psf, channels);
  cv::Mat p = cv::Mat::zeros(psf.size(), CV_32F);
  for (const cv::Mat& c : channels) cv::add(p, c, p, cv::noArray(), CV_32F);
  double sum = 0, mx = 0, my = 0;
  for (int r = 0; r < p.rows; ++r)
    for (int c = 0; c < p.cols; ++c) {
      const double w = p.at<float>(r, c), x = c, y = -r;
      sum += w;
      mx += w * x;
      my += w * y;
    }
  Require(sum > 0, "the moments of an empty point spread");
  mx /= sum;
  my /= sum;
  double sxx = 0, syy = 0, sxy = 0;
  for (int r = 0; r < p.rows; ++r)
    for (int c = 0; c < p.cols; ++c) {
      const double w = p.at<float>(r, c) / sum, x = c - mx, y = -r - my;
      sxx += w * x * x;
      syy += w * y * y;
      sxy += w * x * y;
    }
  const double tr = sxx + syy, det = sxx * syy - sxy * sxy;
  const double l1 = tr / 2 + std::sqrt(std::max(0.0, tr * tr / 4 - det)), l2 = std::max(0.0, tr - l1);
  double angle = 0.5 * std::atan2(2 * sxy, sxx - syy) * 180 / std::numbers::pi;
  if (angle < 0) angle += 180;
  return {4 * std::sqrt(l1), 4 * std::sqrt(l2), angle, sum};
}

}  // namespace lgtsim
