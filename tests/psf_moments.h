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

}  // namespace lgtsim::testing
