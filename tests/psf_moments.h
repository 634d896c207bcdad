// Second moments of a point spread image, shared by the PSF tests.
#pragma once
#include <opencv2/core.hpp>

#include <algorithm>
#include <cmath>
#include <numbers>

namespace lgtsim::testing {

// Second moments of a PSF image in display coordinates (x right, y up).
struct Moments {
  double major_diameter, minor_diameter, major_angle_deg;  // angle in [0, 180)
  double sum, mean_diameter;  // total weight; 4 sqrt of the mean of both variances
};
inline Moments MeasureSpread(const cv::Mat& psf) {
  double sum = 0, mx = 0, my = 0;
  for (int r = 0; r < psf.rows; ++r)
    for (int c = 0; c < psf.cols; ++c) {
      const double w = psf.at<float>(r, c), x = c, y = -r;
      sum += w; mx += w * x; my += w * y;
    }
  mx /= sum; my /= sum;
  double sxx = 0, syy = 0, sxy = 0;
  for (int r = 0; r < psf.rows; ++r)
    for (int c = 0; c < psf.cols; ++c) {
      const double w = psf.at<float>(r, c) / sum, x = c - mx, y = -r - my;
      sxx += w * x * x; syy += w * y * y; sxy += w * x * y;
    }
  const double tr = sxx + syy, det = sxx * syy - sxy * sxy;
  const double l1 = tr / 2 + std::sqrt(std::max(0.0, tr * tr / 4 - det));
  const double l2 = std::max(0.0, tr - l1);
  double angle = 0.5 * std::atan2(2 * sxy, sxx - syy) * 180 / std::numbers::pi;
  if (angle < 0) angle += 180;
  // A uniform disc (ellipse) of diameter d has variance d^2 / 16 along its axis.
  return {4 * std::sqrt(l1), 4 * std::sqrt(l2), angle, sum, 4 * std::sqrt(tr / 2)};
}

}  // namespace lgtsim::testing
