#include "calibration/camera_optics.h"

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <filesystem>

#include "core/error.h"

namespace lgtsim::calibration {

CameraOptics ReadCameraOptics(const std::string& path) {
  Require(std::filesystem::is_regular_file(path), "camera model '" + path + "' does not exist");
  cv::FileStorage fs;
  try {
    fs.open(path, cv::FileStorage::READ);
  } catch (const cv::Exception& e) {
    throw Error("camera model '" + path + "' cannot be read: " + e.what());
  }
  Require(fs.isOpened(),
          "camera model '" + path + "' cannot be read as OpenCV FileStorage (YAML, XML or JSON)");
  cv::Mat k, d;
  try {
    fs["camera_matrix"] >> k;
    fs["distortion_coefficients"] >> d;
  } catch (const cv::Exception& e) {
    throw Error("camera model '" + path + "': " + e.what());
  }
  Require(!k.empty() && k.rows == 3 && k.cols == 3,
          "camera model '" + path + "' needs a 3x3 camera_matrix (as cv::calibrateCamera writes it)");
  Require(!d.empty() && (d.rows == 1 || d.cols == 1),
          "camera model '" + path + "' needs distortion_coefficients (k1 k2 p1 p2 [k3 ...])");
  CameraOptics o;
  k.convertTo(k, CV_64F);
  d.convertTo(d, CV_64F);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) {
      o.camera_matrix(r, c) = k.at<double>(r, c);
      Require(std::isfinite(o.camera_matrix(r, c)),
              "camera model '" + path + "': camera_matrix is not finite");
    }
  Require(o.camera_matrix(0, 0) > 0 && o.camera_matrix(1, 1) > 0,
          "camera model '" + path + "': the focal lengths fx, fy must be > 0");
  for (int i = 0; i < static_cast<int>(d.total()); ++i) o.distortion.push_back(d.at<double>(i));
  const size_t n = o.distortion.size();
  Require(n == 4 || n == 5 || n == 8 || n == 12 || n == 14,
          "camera model '" + path + "': distortion_coefficients must be 4, 5, 8, 12 or 14 numbers");
  for (double v : o.distortion)
    Require(std::isfinite(v), "camera model '" + path + "': a distortion coefficient is not finite");
  int w = 0, h = 0;
  if (!fs["image_width"].empty()) fs["image_width"] >> w;
  if (!fs["image_height"].empty()) fs["image_height"] >> h;
  o.image_size = {w, h};
  return o;
}

cv::Mat Undistort(const cv::Mat& image, const CameraOptics& o) {
  Require(o.image_size.area() == 0 || o.image_size == image.size(),
          "the camera model is for " + std::to_string(o.image_size.width) + "x" +
              std::to_string(o.image_size.height) + " images, the photograph is " +
              std::to_string(image.cols) + "x" + std::to_string(image.rows));
  cv::Mat out;
  cv::undistort(image, out, cv::Mat(o.camera_matrix), cv::Mat(o.distortion), cv::Mat(o.camera_matrix));
  return out;
}

}  // namespace lgtsim::calibration
