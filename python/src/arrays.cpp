#include "arrays.h"

#include <string>

#include "core/error.h"

namespace lgtsim::python {

cv::Mat ColorView(const ColorArray& a, const char* what) {
  Require(a.shape(2) == 3,
          std::string(what) + ": expected shape (H, W, 3), got last axis " + std::to_string(a.shape(2)));
  Require(a.shape(0) > 0 && a.shape(1) > 0, std::string(what) + ": empty image");
  return cv::Mat(static_cast<int>(a.shape(0)), static_cast<int>(a.shape(1)), CV_32FC3,
                 const_cast<float*>(a.data()));
}

cv::Mat DepthView(const DepthArray& a, const char* what) {
  Require(a.shape(0) > 0 && a.shape(1) > 0, std::string(what) + ": empty image");
  return cv::Mat(static_cast<int>(a.shape(0)), static_cast<int>(a.shape(1)), CV_32FC1,
                 const_cast<float*>(a.data()));
}

FloatArray ToArray(cv::Mat m) {
  Require(m.depth() == CV_32F && (m.channels() == 1 || m.channels() == 3), "internal: not a float image");
  if (!m.isContinuous()) m = m.clone();
  auto* owner = new cv::Mat(std::move(m));
  nb::capsule free_owner(owner, [](void* p) noexcept { delete static_cast<cv::Mat*>(p); });
  const size_t rows = owner->rows, cols = owner->cols, channels = owner->channels();
  float* data = owner->ptr<float>();
  if (channels == 1) return FloatArray(data, {rows, cols}, free_owner);
  return FloatArray(data, {rows, cols, channels}, free_owner);
}

}  // namespace lgtsim::python
