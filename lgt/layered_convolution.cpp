#include "lgt/layered_convolution.h"

#include <opencv2/imgproc.hpp>

#include <algorithm>

#include "core/error.h"
#include "lgt/light_gathering_tree.h"

namespace lgtsim {

cv::Mat PlaneKernel(const Eye& eye, const PupilGrid& grid, double D, double focal_px) {
  const LightGatheringTree t = BuildTree(eye, grid, DepthPlanes(D, D, 1), focal_px);
  const int r = std::max(t.MaxOffsetX(), t.MaxOffsetY());
  cv::Mat k = cv::Mat::zeros(2 * r + 1, 2 * r + 1, CV_32FC1);
  for (int i = 1; i < t.node_count(); ++i) k.at<float>(r + t.dy[i], r + t.dx[i]) += t.weight[i];
  return k;
}

cv::Mat RenderLayered(const cv::Mat& color, const PlaneStack& stack, const Eye& eye, const PupilGrid& grid,
                      double focal_px) {
  Require(color.type() == CV_32FC3, "layered convolution needs float RGB");
  RequireStackOfSize(stack, color.size(), "layered convolution");
  const cv::Mat& plane_index = stack.index;
  const DepthPlanes& planes = stack.planes;
  cv::Mat sum = cv::Mat::zeros(color.size(), CV_32FC3);
  cv::Mat alpha_sum = cv::Mat::zeros(color.size(), CV_32FC1);
  cv::Mat transmittance(color.size(), CV_32FC1, cv::Scalar(1));
  for (int k = 0; k < planes.count(); ++k) {  // front (near) to back
    cv::Mat mask;
    cv::compare(plane_index, k, mask, cv::CMP_EQ);
    if (cv::countNonZero(mask) == 0) continue;
    cv::Mat alpha;
    mask.convertTo(alpha, CV_32F, 1.0 / 255);
    cv::Mat layer = cv::Mat::zeros(color.size(), CV_32FC3);
    color.copyTo(layer, mask);
    const cv::Mat kernel = PlaneKernel(eye, grid, planes.diopters(k), focal_px);
    cv::Mat blurred_layer, blurred_alpha;
    cv::filter2D(layer, blurred_layer, CV_32F, kernel, {-1, -1}, 0, cv::BORDER_REPLICATE);
    cv::filter2D(alpha, blurred_alpha, CV_32F, kernel, {-1, -1}, 0, cv::BORDER_REPLICATE);
    cv::Mat t3;
    cv::merge(std::vector<cv::Mat>{transmittance, transmittance, transmittance}, t3);
    sum += blurred_layer.mul(t3);
    alpha_sum += blurred_alpha.mul(transmittance);
    transmittance = transmittance.mul(1.0 - blurred_alpha);
  }
  cv::Mat a3, out;
  cv::Mat safe = cv::max(alpha_sum, 1e-6);
  cv::merge(std::vector<cv::Mat>{safe, safe, safe}, a3);
  cv::divide(sum, a3, out);
  return out;
}

}  // namespace lgtsim
