#include "lgt/model_budget.h"

#include <algorithm>
#include <cmath>

#include "core/error.h"
#include "core/planes.h"
#include "core/pupil.h"

namespace lgtsim {

ModelChoice ChooseModel(const cv::Mat& depth_m, const Eye& eye, double focal_px, const ModelBudget& b) {
  ValidateEye(eye);
  Require(b.blur_error_px > 0 && b.ray_spacing_px > 0, "the model budget must be positive");
  double z_min, z_max;
  cv::minMaxLoc(depth_m, &z_min, &z_max);
  Require(z_min > 0 && std::isfinite(z_max), "depth must be finite and positive");
  const double d_near = 1.0 / z_min, d_far = 1.0 / z_max;
  const double scale = focal_px * eye.pupil_mm * 1e-3;  // blur pixels per diopter of defocus
  ModelChoice c;
  // Planes: blur-diameter error f A step / 2 <= blur_error_px.
  c.range_blur_px = scale * (d_near - d_far);
  c.planes = c.range_blur_px <= 2 * b.blur_error_px
                 ? 1
                 : std::min(255, static_cast<int>(std::ceil(c.range_blur_px / (2 * b.blur_error_px))) + 1);
  const DepthPlanes planes(d_near, d_far, c.planes);
  {
    const cv::Mat index = planes.IndexMap(depth_m);
    std::vector<int> hist(planes.count(), 0);
    for (int y = 0; y < index.rows; ++y)
      for (int x = 0; x < index.cols; ++x) hist[index.at<uchar>(y, x)]++;
    c.occupied_planes =
        static_cast<int>(std::count_if(hist.begin(), hist.end(), [](int n) { return n > 0; }));
  }
  // Rays: the largest blur is at an end of the range, in one of the meridians.
  for (double D : {d_near, d_far})
    c.max_blur_px = std::max(c.max_blur_px, 2 * MaxRayOffsetPx(eye, D, focal_px));
  c.grid_radius =
      c.max_blur_px < b.ray_spacing_px
          ? 0
          : std::max(b.min_grid_radius, static_cast<int>(std::ceil(c.max_blur_px / (2 * b.ray_spacing_px))));
  c.rays = LatticePointsInDisc(c.grid_radius);
  return c;
}

}  // namespace lgtsim
