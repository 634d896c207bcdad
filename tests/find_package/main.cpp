// Renders a two-plane synthetic scene for a 1 D myope through the installed
// library and checks that the near half is blurred and the far half is not.
#include <cstdio>

#include "core/pupil.h"
#include "core/scene.h"
#include "lgt/render.h"

int main() {
  using namespace lgtsim;
  cv::Mat color(32, 64, CV_32FC3), depth(32, 64, CV_32FC1);
  for (int y = 0; y < 32; ++y)
    for (int x = 0; x < 64; ++x) {
      const float v = ((x / 2 + y / 2) % 2) ? 1.0f : 0.0f;  // a 2-px checkerboard
      color.at<cv::Vec3f>(y, x) = {v, v, v};
      depth.at<float>(y, x) = x < 32 ? 0.25f : 1.0f;  // 4 D on the left, 1 D on the right
    }
  const RgbdScene scene = MakeScene(color, depth, 500.0);
  Eye eye;
  eye.refraction = {1, 0, 0};  // focused at 1 m
  eye.pupil_mm = 4;
  RenderSettings settings;
  const cv::Mat out = Render(scene, eye, settings).image;
  cv::Scalar m_near, s_near, m_far, s_far;
  cv::meanStdDev(out(cv::Rect(8, 8, 16, 16)), m_near, s_near);
  cv::meanStdDev(out(cv::Rect(40, 8, 16, 16)), m_far, s_far);
  std::printf("contrast near %.3f, far %.3f\n", s_near[0], s_far[0]);
  return s_near[0] < 0.5 * s_far[0] && s_far[0] > 0.3 ? 0 : 1;
}
