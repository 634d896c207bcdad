// The camera's own optics, as OpenCV models them: the camera matrix K and the
// distortion coefficients (k1, k2, p1, p2[, k3...]) that cv::calibrateCamera
// fits and cv::FileStorage writes (YAML or JSON, keys "camera_matrix" and
// "distortion_coefficients", as OpenCV's calibration sample writes them).
// The lens calibration (lens_calibration.h) undistorts both photographs with
// them (cv::undistort, the same K out) before it looks at a dot, so that the
// trial lens's magnification is not mixed with the camera's distortion
// (which moves a magnified dot by k1 (M^2 - 1) r^2 relative to the reference).
// Errors throw lgtsim::Error.
#pragma once
#include <opencv2/core.hpp>

#include <string>
#include <vector>

namespace lgtsim::calibration {

struct CameraOptics {
  cv::Matx33d camera_matrix = cv::Matx33d::eye();
  std::vector<double> distortion;  // OpenCV's order: k1, k2, p1, p2, k3, ...
  cv::Size image_size{0, 0};       // 0 x 0: not stated in the file
};

// Reads `path` (cv::FileStorage: .yml, .yaml, .xml or .json); throws on a
// missing file or key, a non-3x3 camera matrix, a focal length <= 0, or
// coefficients that are not 4, 5, 8, 12 or 14 finite numbers.
CameraOptics ReadCameraOptics(const std::string& path);

// `image` (any type cv::remap takes) undistorted with `optics`, bilinearly;
// throws when the file's stated image size differs from the image's.
cv::Mat Undistort(const cv::Mat& image, const CameraOptics& optics);

}  // namespace lgtsim::calibration
