// --planes auto / --rays auto keep the image within the error budget
// (PSNR >= 40 dB and SSIM >= 0.99 on 8-bit sRGB, against 256 planes and a
// pupil grid at least twice as dense, radius 40 to 60 steps) while using fewer planes than 14 where the scene
// allows and more rays than 317 where the blur needs them.
#include <gtest/gtest.h>

#include <algorithm>

#include <opencv2/imgproc.hpp>

#include "core/scene.h"
#include "lgt/model_budget.h"
#include "lgt/render.h"
#include "test_util.h"
#include "validate/metrics.h"

namespace lgtsim {
namespace {

struct Outcome {
  ModelChoice choice;
  ImageComparison score;
};

// Auto model vs the reference model on a window (the reference's 256-plane,
// dense tree is costly on the whole frame; the window holds depth edges).
Outcome Check(const RgbdScene& s, const Eye& e, cv::Rect window) {
  const ModelChoice c = ChooseModel(s.depth_m, e, s.focal_px);
  RenderSettings chosen = TreeSettings();
  chosen.planes = c.planes;
  chosen.rays = c.rays;
  chosen.window = window;
  RenderSettings reference = chosen;
  reference.planes = 255;  // "256 planes": the byte plane map holds 255 at most
  reference.rays = LatticePointsInDisc(std::clamp(2 * c.grid_radius, 40, 60));
  const cv::Mat a = Render(s, e, chosen).image, b = Render(s, e, reference).image;
  return {c, Compare(EncodeEightBit(b), EncodeEightBit(a))};
}

RgbdScene Motorcycle(double depth_scale) {
  SceneOptions o;
  o.depth_scale = depth_scale;
  return LoadMiddlebury(testing::MotorcycleDir(), o);
}

TEST(ModelBudget, MotorcycleMeetsBudgetWithFewerPlanes) {
  const cv::Rect window(300, 150, 160, 120);  // the engine and the wheel against the background
  for (double scale : {1.0, 0.4}) {
    const RgbdScene s = Motorcycle(scale);
    for (Refraction r :
         {Refraction{3, 0, 0}, Refraction{0.5, 0, 0}, Refraction{1, 3, 20}, Refraction{-0.3, 0, 0}}) {
      Eye e;
      e.refraction = r;
      const Outcome o = Check(s, e, window);
      SCOPED_TRACE(::testing::Message()
                   << "depth scale " << scale << " S " << r.sphere_D << " C " << r.cylinder_D << ": "
                   << o.choice.planes << " planes, " << o.choice.rays << " rays, PSNR " << o.score.psnr
                   << " SSIM " << o.score.ssim);
      EXPECT_GE(o.score.psnr, 40.0);
      EXPECT_GE(o.score.ssim, 0.99);
      EXPECT_LT(o.choice.planes, 14);
    }
  }
  // The figures the closing note quotes: depth scale 1 -> 4 planes, 0.4 -> 7 (4 mm pupil).
  Eye e;
  e.refraction = {3, 0, 0};
  EXPECT_EQ(ChooseModel(Motorcycle(1.0).depth_m, e, 994.978).planes, 4);
  EXPECT_EQ(ChooseModel(Motorcycle(0.4).depth_m, e, 994.978).planes, 7);
}

TEST(ModelBudget, LargeBlurGetsMoreRaysThan317) {
  const RgbdScene s = Motorcycle(1.0);
  Eye e;
  e.refraction = {6, 0, 0};  // blur ~ 23 px
  e.pupil_mm = 4;
  const Outcome o = Check(s, e, {300, 150, 96, 64});
  EXPECT_GT(o.choice.rays, 317);
  EXPECT_GE(o.score.psnr, 40.0);
  EXPECT_GE(o.score.ssim, 0.99);
}

TEST(ModelBudget, EyeChartGetsOnePlane) {
  cv::Mat color(200, 300, CV_32FC3, cv::Scalar::all(0.8));
  cv::rectangle(color, {100, 50, 60, 80}, cv::Scalar::all(0.02), cv::FILLED);
  const RgbdScene chart = MakeScene(color, cv::Mat(200, 300, CV_32FC1, cv::Scalar(7.0)), 1000);
  Eye e;
  e.refraction = {1, 0, 0};
  EXPECT_EQ(ChooseModel(chart.depth_m, e, chart.focal_px).planes, 1);
}

TEST(ModelBudget, SyntheticOccluderMeetsBudget) {
  // A near occluder (0.5 m) over a far textured wall (2 m): 1.5 D apart.
  cv::Mat color(160, 200, CV_32FC3), depth(160, 200, CV_32FC1, cv::Scalar(2.0));
  for (int y = 0; y < 160; ++y)
    for (int x = 0; x < 200; ++x)
      color.at<cv::Vec3f>(y, x) =
          ((x / 6 + y / 6) % 2) ? cv::Vec3f(0.9f, 0.8f, 0.2f) : cv::Vec3f(0.1f, 0.2f, 0.6f);
  cv::circle(depth, {100, 80}, 35, cv::Scalar(0.5), cv::FILLED);
  cv::circle(color, {100, 80}, 35, cv::Scalar(0.8, 0.1, 0.1), cv::FILLED);
  const RgbdScene s = MakeScene(color, depth, 800);
  for (Refraction r :
       {Refraction{1.2, 0, 0}, Refraction{2, 0, 0}, Refraction{3.5, 0, 0}, Refraction{1, 2, 30}}) {
    Eye e;
    e.refraction = r;
    e.pupil_mm = 3;
    const Outcome o = Check(s, e, {40, 20, 120, 120});
    SCOPED_TRACE(::testing::Message()
                 << "S " << r.sphere_D << " C " << r.cylinder_D << ": " << o.choice.planes << " planes, "
                 << o.choice.rays << " rays, PSNR " << o.score.psnr << " SSIM " << o.score.ssim);
    EXPECT_GE(o.score.psnr, 40.0);
    EXPECT_GE(o.score.ssim, 0.99);
  }
}

}  // namespace
}  // namespace lgtsim
