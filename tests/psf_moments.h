// Second moments of a point spread image, shared by the PSF tests: the
// library's moment ellipse (lgt/point_spread.h) and the mean diameter.
#pragma once
#include <opencv2/core.hpp>

#include <cmath>

#include "lgt/point_spread.h"

namespace lgtsim::testing {

// Second moments of a PSF image in display coordinates (x right, y up).
struct Moments {
  double major_diameter, minor_diameter, major_angle_deg;  // angle in [0, 180)
  double sum, mean_diameter;  // total weight; 4 sqrt of the mean of both variances
};
inline Moments MeasureSpread(const cv::Mat& psf) {
  const MomentEllipse e = MeasureMomentEllipse(psf);
  // major^2 + minor^2 = 16 (l1 + l2): the mean variance's diameter.
  const double mean = std::sqrt((e.major_px * e.major_px + e.minor_px * e.minor_px) / 2);
  return {e.major_px, e.minor_px, e.major_angle_deg, e.sum, mean};
}

// The radial second moment <x^2 + y^2> about the centre pixel, counting only
// the pixels within `window` px of it (a wave-optics PSF's second moment
// diverges with its rings, so PSFs are compared in the same window), and its
// diameter 4 sqrt(<x^2 + y^2> / 2).
inline double WindowedRadialVariance(const cv::Mat& psf, double window) {
  const int c = psf.rows / 2;
  double sum = 0, m2 = 0;
  for (int r = 0; r < psf.rows; ++r)
    for (int q = 0; q < psf.cols; ++q) {
      const double d2 = double(r - c) * (r - c) + double(q - c) * (q - c);
      if (d2 > window * window) continue;
      const double w = psf.at<float>(r, q);
      sum += w;
      m2 += w * d2;
    }
  return m2 / sum;
}
inline double WindowedDiameter(const cv::Mat& psf, double window) {
  return 4 * std::sqrt(WindowedRadialVariance(psf, window) / 2);
}

}  // namespace lgtsim::testing
