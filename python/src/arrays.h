// numpy <-> cv::Mat for the Python module: float32 C-contiguous arrays in,
// arrays that own a cv::Mat out (no copy either way where the layout allows).
#pragma once
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <opencv2/core.hpp>

namespace lgtsim::python {

namespace nb = nanobind;

using ColorArray = nb::ndarray<const float, nb::ndim<3>, nb::c_contig, nb::device::cpu>;
using DepthArray = nb::ndarray<const float, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using FloatArray = nb::ndarray<nb::numpy, float>;

// A cv::Mat header over a (H, W, 3) array: valid while the array lives.
cv::Mat ColorView(const ColorArray& a, const char* what);
// A cv::Mat header over a (H, W) array.
cv::Mat DepthView(const DepthArray& a, const char* what);
// An array that owns `m` (CV_32F with 1 or 3 channels): (H, W) or (H, W, 3).
FloatArray ToArray(cv::Mat m);

}  // namespace lgtsim::python
