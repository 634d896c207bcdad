#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <cmath>
#include <cstdio>
#include <numbers>

#include "core/error.h"
#include "core/image.h"
#include "core/scene.h"
#include "lgt/layered_convolution.h"
#include "lgt/light_gathering_tree.h"
#include "lgt/packed_tree.h"
#include "lgt/point_spread.h"
#include "lgt/render.h"
#include "psf_moments.h"
#include "test_util.h"

namespace lgtsim {
namespace {

using testing::MeasureSpread;
using testing::Moments;

double AngleDiff(double a, double b) {
  double d = std::fmod(std::abs(a - b), 180.0);
  return std::min(d, 180.0 - d);
}

TEST(PointSpread, DiscDiameterMatchesDefocusFormula) {
  // Diameter f_px * A * |D - (S + a)| within 1 px (the acceptance tolerance:
  // cells are whole pixels, so the footprint's edge is uncertain by half a
  // pixel on each side).
  const double f = 1000;
  struct Case {
    double S, pupil_mm, a, D;
  } cases[] = {{3, 4, 0, 0.5},  {1, 4, 0, 3},      {0.5, 6, 0.6, 0.2},
               {-0.3, 3, 0, 2}, {2, 2, 1.5, 0.25}, {0, 5, 0, 4}};
  for (const Case& c : cases) {
    Eye e;
    e.refraction = {c.S, 0, 0};
    e.pupil_mm = c.pupil_mm;
    e.accommodation_D = c.a;
    const double expected = f * c.pupil_mm * 1e-3 * std::abs(c.D - (c.S + c.a));
    const Moments m = MeasureSpread(RenderPointSpread(e, MakePupilGrid(317), c.D, f));
    EXPECT_NEAR(m.major_diameter, expected, 1.0) << "S " << c.S << " pupil " << c.pupil_mm << " a " << c.a;
    EXPECT_NEAR(m.minor_diameter, expected, 1.0) << "S " << c.S << " pupil " << c.pupil_mm << " a " << c.a;
  }
}

TEST(PointSpread, AstigmaticEllipseAlongAxisAndPerpendicular) {
  const double f = 1000;
  for (double axis : {0.0, 20.0, 45.0, 70.0, 135.0}) {
    // S = 1, C = 2, point at 1 D: nothing along the axis (power 1), a line
    // of 2 D * 4 mm * f = 8 px along axis + 90 (power 3).
    Eye e;
    e.refraction = {1, 2, axis};
    const Moments line = MeasureSpread(RenderPointSpread(e, MakePupilGrid(317), 1.0, f));
    EXPECT_NEAR(line.major_diameter, 8.0, 1.0) << axis;
    EXPECT_LT(line.minor_diameter, 1.0) << axis;
    EXPECT_LT(AngleDiff(line.major_angle_deg, axis + 90), 3.0) << axis;
    // S = 1, C = 3 at 0.25 D: diameters 3 px along the axis, 15 px across (x4 mm).
    e.refraction = {1, 3, axis};
    const Moments ell = MeasureSpread(RenderPointSpread(e, MakePupilGrid(317), 0.25, f));
    EXPECT_NEAR(ell.major_diameter, f * 4e-3 * 3.75, 1.0) << axis;
    EXPECT_NEAR(ell.minor_diameter, f * 4e-3 * 0.75, 1.0) << axis;
    EXPECT_LT(AngleDiff(ell.major_angle_deg, axis + 90), 3.0) << axis;
  }
}

RgbdScene Motorcycle(double depth_scale = 1.0) {
  SceneOptions o;
  o.depth_scale = depth_scale;
  return LoadMiddlebury(testing::MotorcycleDir(), o);
}

TEST(Render, PlaneInFocusIsIdenticalToInput) {
  RgbdScene s = Motorcycle();
  s.depth_m.setTo(0.5);  // one plane at 2 D
  Eye e;
  e.refraction = {2.0, 0, 0};
  const RenderResult r = Render(s, e, TreeSettings());
  EXPECT_EQ(r.tree.node_count(), 2);  // root + one cell: every ray meets at the centre
  EXPECT_EQ(testing::MaxAbsDiff(r.image, s.color), 0.0);
}

TEST(Render, UniformColourStaysUniform) {
  // Weights sum to 1 along every path, so a uniform image stays uniform to float
  // rounding (317 additions of ~1/317: 1e-6 relative is ample).
  RgbdScene s = Motorcycle(0.4);
  s.color.setTo(cv::Scalar(0.2, 0.5, 0.8));
  Eye e;
  e.refraction = {1, 3, 20};
  const RenderResult r = Render(s, e, TreeSettings());
  cv::Mat expected(s.color.size(), CV_32FC3, cv::Scalar(0.2, 0.5, 0.8));
  EXPECT_LT(testing::MaxAbsDiff(r.image, expected), 1e-6);
  double total = 0;
  for (int i = 0; i < r.tree.node_count(); ++i)
    if (r.tree.level[i] == r.tree.plane_count) total += r.tree.weight[i];
  EXPECT_NEAR(total, 1.0, 1e-6);
}

TEST(Render, PlusAndMinusCylinderFormsAgree) {
  const RgbdScene s = Motorcycle(0.4);
  Eye minus, plus;
  minus.refraction = ParsePrescription("-0.50 -1.00 x 20");
  plus.refraction = ParsePrescription("-1.50 +1.00 x 110");
  const RenderResult a = Render(s, minus, TreeSettings()), b = Render(s, plus, TreeSettings());
  // The 90-degree-rotated square grid is the same ray set, summed in another
  // order: equal to float rounding of ~317 terms.
  EXPECT_LT(testing::MaxAbsDiff(a.image, b.image), 1e-5);
  EXPECT_EQ(a.tree.node_count(), b.tree.node_count());
}

TEST(Gather, TwoPlaneOccluderByHand) {
  // One image row of 12 pixels: x <= 4 an occluder on the near plane (2 D),
  // x >= 5 the background on the far plane (1 D). f = 1000 px. Four rays:
  //   A  p = 0,      s = 0       -> cells  0 (near),  0 (far)
  //   B  p = +2 mm,  s = 0       -> cells +4,        +2
  //   C  p = -2 mm,  s = 0       -> cells -4,        -2
  //   E  p = +2 mm,  s = -6 mrad -> cells -2,        -4
  std::vector<PupilRay> rays = {{0, 0, 0, 0}, {0.002, 0, 0, 0}, {-0.002, 0, 0, 0}, {0.002, 0, -0.006, 0}};
  const DepthPlanes planes(2.0, 1.0, 2);
  const LightGatheringTree t = BuildTree(rays, planes, 1000);
  EXPECT_EQ(t.node_count(), 1 + 4 + 4);
  cv::Mat color(1, 12, CV_32FC3), depth(1, 12, CV_32FC1);
  for (int x = 0; x < 12; ++x) {
    color.at<cv::Vec3f>(0, x) = cv::Vec3f(x, 10 * x, 100 * x) / 1000.0f;
    depth.at<float>(0, x) = x <= 4 ? 0.5f : 1.0f;
  }
  const PlaneStack stack{planes, planes.IndexMap(depth)};
  const cv::Mat out = Gather(t, color, stack);
  auto I = [&](int x) { return color.at<cv::Vec3f>(0, x); };
  // Pixel 7: A hits 7; B passes 11, hits 9; C hits the occluder at 3;
  // E passes 5, then meets the occluder (3) behind it: disocclusion, takes 5.
  const cv::Vec3f p7 = (I(7) + I(9) + I(3) + I(5)) / 4.0f;
  // Pixel 2 (occluder): A hits 2; B passes 6, meets 4 on the far plane, which is
  // occluder: disocclusion takes 6; C and E hit 0 (clamped / direct).
  const cv::Vec3f p2 = (I(2) + I(6) + I(0) + I(0)) / 4.0f;
  // Pixel 9: A 9; B passes 11 (clamped), hits 11; C passes 5, hits 7; E passes 7, hits 5.
  const cv::Vec3f p9 = (I(9) + I(11) + I(7) + I(5)) / 4.0f;
  for (int ch = 0; ch < 3; ++ch) {
    EXPECT_NEAR(out.at<cv::Vec3f>(0, 7)[ch], p7[ch], 1e-7);
    EXPECT_NEAR(out.at<cv::Vec3f>(0, 2)[ch], p2[ch], 1e-7);
    EXPECT_NEAR(out.at<cv::Vec3f>(0, 9)[ch], p9[ch], 1e-7);
  }
  EXPECT_LT(testing::MaxAbsDiff(out, GatherRecursive(t, color, stack)), 1e-7);
}

TEST(Gather, FlatGatherEqualsPaperRecursion) {
  const RgbdScene s = Motorcycle(0.4);
  Eye e;
  e.refraction = {1, 3, 20};
  const RenderResult r = Render(s, e, TreeSettings());
  // Same nodes and terms; the recursion sums per subtree, the flat gather in
  // one running sum: float rounding of ~317 terms of values <= 1, bounded by
  // 317 * 2^-24 = 2e-5 and in practice ~1e-6. Tolerance 1e-5.
  EXPECT_LT(testing::MaxAbsDiff(r.image, GatherRecursive(r.tree, s.color, MakePlaneStack(s, 14))), 1e-5);
}

TEST(Gather, EveryKernelEqualsScalarWalkBitForBit) {
  // Each packet kernel adds the same terms in the same order with the same
  // roundings as the one-pixel walk: forced one by one (runtime dispatch, so
  // the AVX2 kernel runs on an AVX-512 machine too), the images must be
  // identical (tolerance 0), on the full frame and on a crop at the border.
  int checked = 0;
  for (double scale : {0.4, 1.0}) {
    const RgbdScene s = Motorcycle(scale);
    Eye e;
    e.refraction = {1, 3, 20};
    e.accommodation_D = 0.3;
    const PlaneStack stack = MakePlaneStack(s, 14);
    const PackedTree packed = PackTree(BuildTree(e, MakePupilGrid(317), stack.planes, s.focal_px), s.width());
    for (cv::Rect window : {cv::Rect(), cv::Rect(0, 380, 133, 117)}) {
      const cv::Mat scalar = Gather(packed, s.color, stack, window, TreeKernel::kScalar);
      for (TreeKernel k : {TreeKernel::kAvx2, TreeKernel::kAvx512, TreeKernel::kAuto}) {
        if (!TreeKernelAvailable(k)) {
          std::printf("tree kernel %s: not on this CPU, not checked\n", Name(k));
          continue;
        }
        EXPECT_EQ(testing::MaxAbsDiff(Gather(packed, s.color, stack, window, k), scalar), 0.0)
            << Name(k) << " scale " << scale;
        ++checked;
      }
    }
  }
  EXPECT_GE(checked, 4) << "at least AVX2 and auto on every x86-64 machine CI runs on";
}

TEST(Gather, RefusesAKernelTheCpuLacksAndAMismatchedPacking) {
  const RgbdScene s = Motorcycle(0.4);
  Eye e;
  e.refraction = {3, 0, 0};
  const PlaneStack stack = MakePlaneStack(s, 14);
  const LightGatheringTree tree = BuildTree(e, MakePupilGrid(317), stack.planes, s.focal_px);
  for (TreeKernel k : {TreeKernel::kAvx2, TreeKernel::kAvx512})
    if (!TreeKernelAvailable(k)) EXPECT_THROW(Gather(tree, s.color, stack, {}, k), Error);
  EXPECT_THROW(Gather(PackTree(tree, s.width() + 1), s.color, stack), Error);
  EXPECT_THROW(Gather(tree, s.color, MakePlaneStack(s, 7)), Error);
}

TEST(Gather, CropEqualsWindowOfFullImage) {
  const RgbdScene s = Motorcycle(0.4);
  Eye e;
  e.refraction = {3, 0, 0};
  RenderSettings settings = TreeSettings();
  const RenderResult full = Render(s, e, settings);
  settings.window = {0, 400, 120, 100};  // touches the border
  const RenderResult crop = Render(s, e, settings);
  EXPECT_EQ(testing::MaxAbsDiff(crop.image, full.image(settings.window)), 0.0);
}

TEST(Gather, SameOutputForOneAndTwoThreads) {
  const RgbdScene s = Motorcycle();
  Eye e;
  e.refraction = {3, 0, 0};
  cv::Mat one, two;
  {
    tbb::global_control c(tbb::global_control::max_allowed_parallelism, 1);
    one = Render(s, e, TreeSettings()).image;
  }
  {
    tbb::global_control c(tbb::global_control::max_allowed_parallelism, 2);
    two = Render(s, e, TreeSettings()).image;
  }
  EXPECT_EQ(testing::MaxAbsDiff(one, two), 0.0);
}

TEST(Tree, Uses317RaysAndOneLevelPerPlane) {
  const RgbdScene s = Motorcycle();
  Eye e;
  e.refraction = {3, 0, 0};
  const RenderResult r = Render(s, e, TreeSettings());
  EXPECT_EQ(r.tree.ray_count, 317);
  const auto per_level = r.tree.NodesPerLevel();
  ASSERT_EQ(per_level.size(), 15u);
  EXPECT_EQ(per_level[0], 1);
  for (size_t l = 1; l < per_level.size(); ++l) {
    EXPECT_GE(per_level[l], per_level[l - 1]);  // paths only split
    EXPECT_LE(per_level[l], 317);
  }
}

TEST(Render, RefusesImpossibleParameters) {
  const RgbdScene s = Motorcycle();
  Eye e;
  RenderSettings bad = TreeSettings();
  bad.planes = 0;
  EXPECT_THROW(Render(s, e, bad), Error);
  bad = {};
  bad.rays = 0;
  EXPECT_THROW(Render(s, e, bad), Error);
  e.pupil_mm = -1;
  EXPECT_THROW(Render(s, e, TreeSettings()), Error);
}

}  // namespace
}  // namespace lgtsim

namespace lgtsim {
namespace {

TEST(Layered, EqualsTreeOnOnePlaneAndConservesUniformColour) {
  // On a single plane there is no occlusion: layered convolution and the tree
  // gather the same footprint (filter2D sums in another order: 1e-5).
  RgbdScene s = Motorcycle();
  s.depth_m.setTo(2.0);
  Eye e;
  e.refraction = {3, 1, 30};
  const cv::Mat layered = RenderLayered(s.color, MakePlaneStack(s, 14), e, MakePupilGrid(317), s.focal_px);
  const RenderResult tree = Render(s, e, TreeSettings());
  EXPECT_LT(testing::MaxAbsDiff(layered, tree.image), 1e-5);
  // Many planes, uniform colour: compositing normalised by alpha keeps it uniform.
  RgbdScene u = Motorcycle(0.4);
  u.color.setTo(cv::Scalar(0.3, 0.3, 0.3));
  const cv::Mat l14 = RenderLayered(u.color, MakePlaneStack(u, 14), e, MakePupilGrid(317), u.focal_px);
  EXPECT_LT(testing::MaxAbsDiff(l14, cv::Mat(u.color.size(), CV_32FC3, cv::Scalar::all(0.3))), 1e-5);
}

}  // namespace
}  // namespace lgtsim
