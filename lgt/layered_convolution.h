// The layered-convolution baseline (the family of methods the paper improves
// on, e.g. Barsky's and Kraus & Strengert's): each depth plane's pixels, with
// their coverage as alpha, are convolved with that plane's point spread
// function and the blurred layers are composited front to back ("over"),
// then normalised by the accumulated alpha. The PSF of plane k is the
// footprint of the same pupil grid at D_k (a one-plane tree), so the only
// difference from the tree is how occlusion is handled: here each layer is
// blurred in isolation, which darkens or haloes depth edges. Convolution by
// OpenCV (cv::filter2D, border replicated, as the tree clamps).
#pragma once
#include <opencv2/core.hpp>

#include "core/eye.h"
#include "core/planes.h"
#include "core/pupil.h"

namespace lgtsim {

// The one-plane footprint kernel at `diopters` (CV_32FC1, odd side, sums to 1),
// oriented for correlation: out(c) = sum kernel(o) I(c + o).
cv::Mat PlaneKernel(const Eye& eye, const PupilGrid& grid, double diopters, double focal_px);

// `color` CV_32FC3 linear, of the stack's size.
cv::Mat RenderLayered(const cv::Mat& color, const PlaneStack& stack, const Eye& eye, const PupilGrid& grid,
                      double focal_px);

}  // namespace lgtsim
