// The default render against answers we did not compute with its own model:
// a plane in focus is its input, whatever lies around it; a shifted input
// gives the shifted image; a point's image is centred where the optics put
// it (0 for a symmetric pupil, the mean of f grad W over the pupil for
// coma), for every phase of the point on the pixel and pyramid grids; and
// a Zernike tilt shifts the image as the prism it is. The independent
// thin-lens and wave-optics references are tests/reference and hoa_test.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <map>
#include <random>
#include <utility>
#include <vector>

#include "core/scene.h"
#include "core/zernike.h"
#include "lgt/point_spread.h"
#include "lgt/render.h"
#include "validate/metrics.h"

namespace lgtsim {
namespace {

Eye Sphere(double S, double pupil_mm) {
  Eye e;
  e.refraction.sphere_D = S;
  e.pupil_mm = pupil_mm;
  return e;
}

// A [0, 1]^2 noise texture (every pixel an edge, squared for a photo-like
// histogram), `depth_m(x)` per column.
template <class Depth>
RgbdScene NoiseScene(int w, int h, double focal_px, Depth depth_m, unsigned seed = 5) {
  RgbdScene s;
  s.color.create(h, w, CV_32FC3);
  s.depth_m.create(h, w, CV_32FC1);
  s.focal_px = focal_px;
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(0, 1);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const float r = u(rng), g = u(rng), b = u(rng);
      s.color.at<cv::Vec3f>(y, x) = {r * r, g * g, b * b};
      s.depth_m.at<float>(y, x) = float(depth_m(x));
    }
  return s;
}

// PSNR of two linear images over `roi` (peak 1).
double Psnr(const cv::Mat& a, const cv::Mat& b, cv::Rect roi) {
  cv::Mat d;
  cv::subtract(a(roi), b(roi), d, cv::noArray(), CV_64F);
  const double mse = cv::mean(d.mul(d)).dot(cv::Scalar(1, 1, 1, 0)) / 3;
  return mse == 0 ? 999.0 : 10 * std::log10(1 / mse);
}

// The centroid (x right, y down, pixels) of the first channel.
std::pair<double, double> Centroid(const cv::Mat& rgb) {
  double s = 0, mx = 0, my = 0;
  for (int y = 0; y < rgb.rows; ++y)
    for (int x = 0; x < rgb.cols; ++x) {
      const double v = rgb.at<cv::Vec3f>(y, x)[0];
      s += v;
      mx += v * x;
      my += v * y;
    }
  return {mx / s, my / s};
}

// A black plane at `distance_m` with one white pixel at (x, y).
RgbdScene PointScene(int size, double focal_px, int x, int y, double distance_m) {
  RgbdScene s;
  s.color = cv::Mat::zeros(size, size, CV_32FC3);
  s.depth_m = cv::Mat(size, size, CV_32FC1, cv::Scalar(distance_m));
  s.focal_px = focal_px;
  s.color.at<cv::Vec3f>(y, x) = {1, 1, 1};
  return s;
}

// Half a noise texture at 0.5 m, half at 2 m; the eye focused on each in
// turn (S = 2 D and 0.5 D, 6 mm pupil, f = 800 px: the other half blurred
// by 7.2 px). The half in focus, away from the edge by the other's blur, must
// be the input: >= 60 dB (the plane groups once merged it with its
// neighbours' planes and blurred it to 46 dB; an exact copy is infinite).
TEST(Faithful, PlaneInFocusIsItsInputInATwoDepthScene) {
  const RgbdScene scene = NoiseScene(200, 120, 800, [](int x) { return x < 100 ? 0.5 : 2.0; });
  for (const auto& [S, roi] :
       {std::pair{2.0, cv::Rect(10, 10, 80, 100)}, std::pair{0.5, cv::Rect(110, 10, 80, 100)}}) {
    const RenderResult r = Render(scene, Sphere(S, 6), RenderSettings{});
    const double db = Psnr(r.image, scene.color, roi);
    std::printf("S = %.1f D: the half in focus %.1f dB from the input\n", S, db);
    EXPECT_GE(db, 60.0) << S;
  }
}

// What a shifted input's render must match the shifted render by (dB).
constexpr double kShiftInvarianceDb = 60;

// A shifted input renders the shifted image, at blurs 0.5 to 100 px (a
// single plane of noise at 1 m, 4 mm pupil, f = 500 px; the shift (1, 1) px
// and (3, 2) px, compared where neither image reaches the border band).
// The tree and the trace are shift-invariant by construction (integer
// offsets); the footprint gather's pyramid texels are not, so this is the
// test of its sampling.
TEST(Faithful, ShiftedInputGivesTheShiftedImage) {
  const double f = 500;
  for (const double blur_px : {0.5, 1.0, 3.0, 10.0, 30.0, 100.0}) {
    const int margin = int(blur_px) + 24, side = 2 * margin + 64;
    const RgbdScene a = NoiseScene(side, side, f, [](int) { return 1.0; });
    const double S = 1.0 + blur_px / (4e-3 * f);  // blur = pupil |S - 1| f
    const cv::Mat ra = Render(a, Sphere(S, 4), RenderSettings{}).image;
    for (const auto& [dx, dy] : {std::pair{1, 1}, std::pair{3, 2}}) {
      RgbdScene b = a;
      b.color = a.color.clone();
      for (int y = 0; y < side; ++y)  // the input moved (dx, dy), wrapping around
        for (int x = 0; x < side; ++x)
          b.color.at<cv::Vec3f>(y, x) = a.color.at<cv::Vec3f>((y - dy + side) % side, (x - dx + side) % side);
      const cv::Mat rb = Render(b, Sphere(S, 4), RenderSettings{}).image;
      const cv::Rect roi(margin, margin, 64, 64);
      ASSERT_EQ(Psnr(a.color(roi - cv::Point(dx, dy)), b.color(roi), cv::Rect(0, 0, 64, 64)), 999.0);
      const double db = Psnr(ra(roi - cv::Point(dx, dy)), rb(roi), cv::Rect(0, 0, 64, 64));
      std::printf("blur %5.1f px, shift (%d, %d): %.1f dB\n", blur_px, dx, dy, db);
      EXPECT_GE(db, kShiftInvarianceDb) << blur_px << " " << dx << " " << dy;
    }
  }
}

// A point's image is centred where the optics put it, for every phase of the
// point on the pyramid's texels (0 to 7 px in x and y; texels are up to 8 px
// at these blurs): 0 for a defocused eye (a symmetric pupil), at blurs from
// 0.5 to 120 px. Tolerance 0.05 px, the (a box over the texels
// moved it by up to 1.5 px; linear interpolation of the texel means keeps
// each beam's centroid at its offset, so what is left is float rounding).
TEST(Faithful, PointImageCentredForEveryPhase) {
  const double f = 800;
  for (const double blur_px : {0.5, 3.0, 10.0, 34.8, 120.0}) {
    const int size = int(blur_px) + 48;
    double worst = 0;
    for (int phase = 0; phase < 8; ++phase) {
      const int x = size / 2 + phase, y = size / 2 + (phase * 3) % 8;
      const RgbdScene p = PointScene(size + 8, f, x, y, 1e6);
      const auto [cx, cy] = Centroid(Render(p, Sphere(blur_px / (6e-3 * f), 6), RenderSettings{}).image);
      worst = std::max({worst, std::abs(cx - x), std::abs(cy - y)});
    }
    std::printf("blur %5.1f px: worst centroid error over 8 phases %.4f px\n", blur_px, worst);
    EXPECT_LE(worst, 0.05) << blur_px;
  }
}

// Coma moves the centroid by the mean of f grad W over the pupil (a
// geometric PSF's first moment). Z(3,1) = sqrt(8) (3 rho^3 - 2 rho) cos theta
// has mean d/dx of sqrt(8) c / R; the wearer's view mirrors x (the
// coefficient becomes -c), so with c = 0.4 um over 6 mm at f = 10000 px the
// image moves by -f sqrt(8) c / R = -3.771 px in x. With Z(4,0) (symmetric)
// added, the same. Every phase; tolerance 0.05 px as above.
TEST(Faithful, ComaCentroidIsTheMeanGradientForEveryPhase) {
  const double f = 10000, R = 3e-3, coma_dx = -f * std::sqrt(8.0) * 0.4e-6 / R;
  struct Case {
    const char* name;
    std::map<int, double> c;
    double dx;
  };
  const std::vector<Case> cases = {{"coma", {{OsaIndex(3, 1), 0.4}}, coma_dx},
                                   {"SA", {{OsaIndex(4, 0), 0.3}}, 0},
                                   {"coma + SA", {{OsaIndex(3, 1), 0.4}, {OsaIndex(4, 0), 0.3}}, coma_dx}};
  for (const Case& c : cases) {
    Eye e = Sphere(0, 6);
    e.higher_order = EyeHigherOrders(ZernikeWavefront{6.0, c.c}, 6);
    double worst = 0;
    for (int phase = 0; phase < 4; ++phase) {
      const int x = 80 + phase, y = 80 + (phase * 3) % 4;  // the flare reaches about 60 px
      const auto [cx, cy] = Centroid(Render(PointScene(164, f, x, y, 1e6), e, RenderSettings{}).image);
      std::printf("%s at (%d, %d): centroid (%+.4f, %+.4f), expected (%+.4f, 0)\n", c.name, x, y, cx - x,
                  cy - y, c.dx);
      worst = std::max({worst, std::abs(cx - x - c.dx), std::abs(cy - y)});
    }
    EXPECT_LE(worst, 0.05) << c.name;
  }
}

// Zernike tilt is the prism it is: Z(1,1) = 2 rho cos theta shifts the image
// by -f 2 c / R in x (mirrored, as above), Z(1,-1) = 2 rho sin theta by
// f 2 c / R up the screen (the image lies at +f grad W, y up; the tests'
// rows run down). And the tilt that shrinking the
// pupil brings out of a coma term: Z(3,-1) 0.3 um over 6 mm, seen through
// 4 mm, has mean d/dy of sqrt(8) c (3 r^2 / R0^3 - 2 / R0) = -1.886e-4 rad,
// so at f = 3000 px the image moves 0.566 px down (it was +0.38 px the
// other way when the tilt was dropped; wave optics gives 0.60).
TEST(Faithful, ZernikeTiltShiftsTheImage) {
  struct Case {
    int n, m;
    double c_um, stated_mm, pupil_mm, f, dx, dy;
  };
  const std::vector<Case> cases = {
      {1, 1, 0.5, 4, 4, 1000, -1000 * 2 * 0.5e-6 / 2e-3, 0},
      {1, -1, 0.5, 4, 4, 1000, 0, -1000 * 2 * 0.5e-6 / 2e-3},
      {3, -1, 0.3, 6, 4, 3000, 0, -3000 * std::sqrt(8.0) * 0.3e-6 * (3 * 4e-6 / 27e-9 - 2 / 3e-3)},
  };
  for (const Case& c : cases) {
    Eye e = Sphere(0, c.pupil_mm);
    e.higher_order =
        EyeHigherOrders(ZernikeWavefront{c.stated_mm, {{OsaIndex(c.n, c.m), c.c_um}}}, c.pupil_mm);
    ASSERT_TRUE(e.higher_order) << c.n << " " << c.m;
    const auto [cx, cy] = Centroid(Render(PointScene(65, c.f, 32, 32, 1e6), e, RenderSettings{}).image);
    std::printf("Z(%d,%d) %.2f um: centroid (%+.3f, %+.3f) px, expected (%+.3f, %+.3f)\n", c.n, c.m, c.c_um,
                cx - 32, cy - 32, c.dx, c.dy);
    EXPECT_NEAR(cx - 32, c.dx, 0.05);
    EXPECT_NEAR(cy - 32, c.dy, 0.05);
  }
}

}  // namespace
}  // namespace lgtsim
