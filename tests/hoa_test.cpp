// Higher-order aberrations in the image (core/zernike.h's
// HigherOrderWavefront, core/eye.h's TraceEyeRays): the polynomial is the
// Zernike expansion and its gradient the derivative; rays bend by minus the
// gradient; the project's wave-optics model uses the same wavefront as prysm
// (tests/python/prysm_psf.py, the independent reference); the geometric
// PSF's second moments are within 5 % of prysm's at large aberration for
// coma, trefoil, spherical aberration and the presets; spherical aberration
// moves the paraxial and the best (least RMS spot) focus by the published
// amounts; `trace --sampling grid` still equals the tree with them.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <memory>
#include <numbers>
#include <random>
#include <sstream>

#include "core/error.h"
#include "core/eye.h"
#include "core/pupil.h"
#include "core/scene.h"
#include "core/zernike.h"
#include "lgt/point_spread.h"
#include "lgt/render.h"
#include "prysm_reference.h"
#include "psf_moments.h"
#include "raytrace/plane_stack_tracer.h"
#include "test_util.h"
#include "validate/wave_psf.h"

namespace lgtsim {
namespace {

namespace fs = std::filesystem;
constexpr double kPi = std::numbers::pi;

std::shared_ptr<const HigherOrderWavefront> Hoa(double pupil_mm, std::map<int, double> c) {
  return std::make_shared<const HigherOrderWavefront>(ZernikeWavefront{pupil_mm, std::move(c)});
}

// ---------------------------------------------------------------- the polynomial

// Every term of orders 3..10 at once, random coefficients, at random points:
// the monomial expansion equals sum c_j Z_j(rho, theta) evaluated directly.
// Tolerance 1e-9 of the wavefront's scale: the expansion's monomials of order
// 10 reach ~1e4 and cancel, so double rounding leaves ~1e-12; a wrong term
// would be off by its coefficient (~1e-1 of the scale).
TEST(HigherOrders, PolynomialIsTheZernikeExpansion) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> coef(-0.5, 0.5), unit(0, 1);
  std::map<int, double> c;
  for (int j = OsaIndex(3, -3); j <= OsaIndex(10, 10); ++j) c[j] = coef(rng);
  c[4] = 0.7;  // second order: left to the refraction, not in the polynomial
  const HigherOrderWavefront w({5.0, c});
  EXPECT_EQ(w.zernike().coefficients_um.count(4), 0u);
  const double R = 2.5e-3;
  for (int i = 0; i < 200; ++i) {
    const double rho = std::sqrt(unit(rng)), theta = 2 * kPi * unit(rng);
    double direct = 0;
    for (const auto& [j, cj] : c)
      if (OsaOrders(j).first >= 3) direct += cj * 1e-6 * ZernikeValue(j, rho, theta);
    EXPECT_NEAR(w.WavefrontM(R * rho * std::cos(theta), R * rho * std::sin(theta)), direct, 1e-15)
        << rho << " " << theta;
  }
}

// The gradient against central differences of the value (step 1e-6 R: the
// difference's error is ~1e-12 of the slope) and against the closed form of
// horizontal coma, Z(3,1) = sqrt(8) (3 rho^3 - 2 rho) cos theta, whose
// gradient is sqrt(8) (9 u^2 + 3 v^2 - 2, 6 u v) / R.
TEST(HigherOrders, GradientIsTheDerivative) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> coef(-0.5, 0.5), pos(-0.7, 0.7);
  std::map<int, double> c;
  for (int j = OsaIndex(3, -3); j <= OsaIndex(8, 8); ++j) c[j] = coef(rng);
  const HigherOrderWavefront w({4.0, c});
  const double R = 2e-3, h = 1e-6 * R;
  for (int i = 0; i < 100; ++i) {
    const double x = pos(rng) * R, y = pos(rng) * R;
    const auto g = w.Gradient(x, y);
    const double dx = (w.WavefrontM(x + h, y) - w.WavefrontM(x - h, y)) / (2 * h);
    const double dy = (w.WavefrontM(x, y + h) - w.WavefrontM(x, y - h)) / (2 * h);
    EXPECT_NEAR(g[0], dx, 1e-7 * w.MaxSlope());
    EXPECT_NEAR(g[1], dy, 1e-7 * w.MaxSlope());
  }
  const HigherOrderWavefront coma({4.0, {{OsaIndex(3, 1), 1.0}}});
  for (auto [u, v] : {std::pair{0.3, -0.4}, {0.0, 0.0}, {-0.9, 0.1}}) {
    const auto g = coma.Gradient(u * R, v * R);
    EXPECT_NEAR(g[0], 1e-6 * std::sqrt(8.0) * (9 * u * u + 3 * v * v - 2) / R, 1e-15);
    EXPECT_NEAR(g[1], 1e-6 * std::sqrt(8.0) * 6 * u * v / R, 1e-15);
  }
  // The largest slope of Z(3,1) over the disc is at the rim on the x axis, sqrt(8) 7 / R;
  // MaxSlope is it plus its 2 % margin (the grid has that point).
  EXPECT_NEAR(coma.MaxSlope(), 1.02 * 1e-6 * std::sqrt(8.0) * 7 / R, 1e-12);
}

// Each ray's slope is the sphero-cylinder's minus grad W at its pupil point;
// its start does not move. Exact up to rounding (1e-15 rad).
TEST(HigherOrders, RaysBendByMinusTheGradient) {
  Eye plain;
  plain.refraction = {1.5, 0.75, 30};
  plain.pupil_mm = 5;
  Eye aberrated = plain;
  aberrated.higher_order = Hoa(6, {{OsaIndex(3, -1), 0.4}, {OsaIndex(4, 0), 0.2}, {OsaIndex(5, 3), -0.1}});
  const std::vector<std::pair<double, double>> pts = MakePupilGrid(100).points;
  const auto a = TraceEyeRays(plain, pts), b = TraceEyeRays(aberrated, pts);
  for (size_t i = 0; i < a.size(); ++i) {
    const auto g = aberrated.higher_order->Gradient(a[i].px, a[i].py);
    EXPECT_EQ(a[i].px, b[i].px);
    EXPECT_EQ(a[i].py, b[i].py);
    EXPECT_NEAR(b[i].sx, a[i].sx - g[0], 1e-15);
    EXPECT_NEAR(b[i].sy, a[i].sy - g[1], 1e-15);
  }
  // A wavefront stated over a smaller pupil than the eye's is refused.
  Eye wide = aberrated;
  wide.pupil_mm = 7;
  EXPECT_THROW(ValidateEye(wide), Error);
}

// ---------------------------------------------------------------- against prysm

Eye EyeFor(const testing::PsfCase& c) {
  Eye e;
  e.refraction = {c.defocus_D + 1.0, 0, 0};  // the point at 1 D
  e.pupil_mm = c.pupil_mm;
  e.higher_order = Hoa(c.zernike_pupil_mm, c.display_um);
  return e;
}

WavePsfSpec WaveSpecFor(const testing::PsfCase& c, double focal_px, double wavelength_nm, int size) {
  WavePsfSpec s;
  s.pupil_mm = c.pupil_mm;
  s.wavelength_nm = wavelength_nm;
  s.defocus_axis_D = s.defocus_across_D = c.defocus_D;
  s.focal_px = focal_px;
  s.size = size;
  s.higher_order = Hoa(c.zernike_pupil_mm, c.display_um);
  return s;
}

double TotalVariation(const cv::Mat& a, const cv::Mat& b) {
  return 0.5 * cv::norm(a / cv::sum(a)[0], b / cv::sum(b)[0], cv::NORM_L1);
}

std::map<int, double> Display(const std::optional<ZernikeWavefront>& osa) {
  return ToWearersView(*osa).coefficients_um;
}

// Large aberrations (several waves RMS at 555 nm) over a 4 mm pupil, and the
// presets over their 6 mm pupil (keratoconus alone is 3.6 waves RMS; the
// young eye's 0.13 um is not large, so it is taken with 1.5 D of defocus).
std::vector<testing::PsfCase> LargeAberrations() {
  return {{"horizontal coma", 4, 0, 4, {{OsaIndex(3, 1), 2.0}}},
          {"vertical coma", 4, 0, 4, {{OsaIndex(3, -1), -2.0}}},
          {"trefoil", 4, 0, 4, {{OsaIndex(3, 3), 1.5}}},
          {"oblique trefoil", 4, 0, 4, {{OsaIndex(3, -3), -1.5}}},
          {"spherical aberration", 4, 0, 4, {{OsaIndex(4, 0), 1.0}}},
          {"preset keratoconus", 6, 0, 6, Display(ZernikePreset("keratoconus"))},
          {"preset young + 1.5 D", 6, 1.5, 6, Display(ZernikePreset("young"))}};
}

constexpr double kFocalPx = 1000, kLambdaNm = 555;

// The project's wave model (validate/wave_psf) and prysm compute the same
// PSF from the same wavefront: total variation under 0.005 (measured
// 0.0003-0.0011: prysm's hard-edged 1024-sample pupil and 15 x 15 samples
// per pixel against our anti-aliased pupil and k x k), centroids within
// 0.05 px. A sign or mirror slip in the odd terms would move the centroid by
// pixels and the TV towards 1.
TEST(HigherOrders, WaveModelMatchesPrysm) {
  const std::vector<testing::PsfCase> cases = LargeAberrations();
  std::vector<int> sizes;
  for (const testing::PsfCase& c : cases) sizes.push_back(PointSpreadSize(EyeFor(c), 1.0, kFocalPx));
  const std::vector<cv::Mat> ref = testing::PrysmPsfs(cases, sizes, kFocalPx, kLambdaNm);
  for (size_t i = 0; i < cases.size(); ++i) {
    cv::Mat wave;
    WavePointSpread(WaveSpecFor(cases[i], kFocalPx, kLambdaNm, sizes[i])).convertTo(wave, CV_32F);
    const double tv = TotalVariation(wave, ref[i]);
    const SpreadMoments a = MeasureMoments(wave), b = MeasureMoments(ref[i]);
    std::printf("[ wave vs prysm ] %-22s TV %.4f, centroid (%.3f, %.3f) vs (%.3f, %.3f) px\n",
                cases[i].name.c_str(), tv, a.mean_x, a.mean_y, b.mean_x, b.mean_y);
    EXPECT_LT(tv, 0.005) << cases[i].name;
    EXPECT_NEAR(a.mean_x, b.mean_x, 0.05) << cases[i].name;
    EXPECT_NEAR(a.mean_y, b.mean_y, 0.05) << cases[i].name;
  }
}

// The geometric PSF (the tree of 20000 rays, and the footprint gather with
// its higher-order lattice) against prysm: second moments (major and minor
// diameters) within 5 %, the bound, and the centroid within 5 % of
// the mean diameter (the footprint's coarse texels move it by up to 0.5 px).
// Measured: tree within 1.5 %, footprint within 3 %. Diffraction adds
// little at these sizes (Airy first zero 0.17-0.26 px).
TEST(HigherOrders, GeometricMomentsMatchPrysmAtLargeAberration) {
  const std::vector<testing::PsfCase> cases = LargeAberrations();
  std::vector<int> sizes;
  for (const testing::PsfCase& c : cases) sizes.push_back(PointSpreadSize(EyeFor(c), 1.0, kFocalPx));
  const std::vector<cv::Mat> ref = testing::PrysmPsfs(cases, sizes, kFocalPx, kLambdaNm);
  const PupilGrid grid = MakePupilGrid(20000);
  for (size_t i = 0; i < cases.size(); ++i) {
    const Eye eye = EyeFor(cases[i]);
    const testing::Moments w = testing::MeasureSpread(ref[i]);
    const SpreadMoments wc = MeasureMoments(ref[i]);
    for (const bool tree : {true, false}) {
      const cv::Mat g = tree ? RenderPointSpread(eye, grid, 1.0, kFocalPx, sizes[i])
                             : RenderFootprintPointSpread(eye, 0, 1.0, kFocalPx, sizes[i]);
      const testing::Moments m = testing::MeasureSpread(g);
      const SpreadMoments mc = MeasureMoments(g);
      std::printf(
          "[ geometric vs prysm ] %-22s %-9s major %.2f vs %.2f px, minor %.2f vs %.2f, centroid "
          "(%.2f, %.2f) vs (%.2f, %.2f)\n",
          cases[i].name.c_str(), tree ? "tree" : "footprint", m.major_diameter, w.major_diameter,
          m.minor_diameter, w.minor_diameter, mc.mean_x, mc.mean_y, wc.mean_x, wc.mean_y);
      EXPECT_NEAR(m.major_diameter / w.major_diameter, 1, 0.05)
          << cases[i].name << (tree ? " tree" : " footprint");
      EXPECT_NEAR(m.minor_diameter / w.minor_diameter, 1, 0.05)
          << cases[i].name << (tree ? " tree" : " footprint");
      EXPECT_NEAR(mc.mean_x, wc.mean_x, 0.05 * w.mean_diameter) << cases[i].name;
      EXPECT_NEAR(mc.mean_y, wc.mean_y, 0.05 * w.mean_diameter) << cases[i].name;
    }
  }
}

// ---------------------------------------------------------------- spherical aberration and focus

// Paraxial focus: near the pupil's centre, Z(4,0) = sqrt(5) (6 rho^4 - 6
// rho^2 + 1) acts as defocus -6 sqrt(5) c40 rho^2, so the central rays see a
// refraction (clinical sign) M = 12 sqrt(5) c40 / r^2 more than the
// second-order one: Thibos, Hong, Bradley & Applegate 2004 ("Accuracy and
// precision of objective refraction from wavefront aberrations", J. Vision
// 4:329), the paraxial-curvature refraction M = (-4 sqrt(3) c20 + 12 sqrt(5)
// c40 - ...) / r^2. Rays at rho = 1e-3: the rho^4 term changes -s/p by 2e-6
// of it, so the tolerance is 1e-5 relative.
TEST(HigherOrders, SphericalAberrationMovesTheParaxialFocusByThibos2004) {
  const double c40 = 0.25, r_mm = 2;
  Eye e;
  e.pupil_mm = 2 * r_mm;
  e.higher_order = Hoa(2 * r_mm, {{OsaIndex(4, 0), c40}});
  const auto rays = TraceEyeRays(e, {{1e-3, 0}, {0, 1e-3}});
  const double paraxial_M = 12 * std::sqrt(5.0) * c40 / (r_mm * r_mm);  // clinical: + = hyperopic
  for (const PupilRay& r : rays) {
    const double power = -(r.sx * r.px + r.sy * r.py) / (r.px * r.px + r.py * r.py);  // paper sign
    EXPECT_NEAR(-power, paraxial_M, 1e-5 * paraxial_M);
  }
}

// Best focus of the geometric spot: for W = W040 rho^4 + W020 rho^2 the mean
// square ray error over the pupil, int (4 W040 rho^3 + 2 W020 rho)^2 rho drho,
// is least at W020 = -4/3 W040 (third-order theory, e.g. Mahajan, "Optical
// Imaging and Aberrations" I, the RMS spot of spherical aberration). Z(4,0)
// carries W020 = -W040 = -6 sqrt(5) c40 already, so the spot is smallest with
// a further (P - D) r^2 / 2 = -W040 / 3, i.e. at D = P + 4 sqrt(5) c40 / r^2
// (0.559 D here). The tree's PSF (20000 rays) through focus in 0.02 D steps
// from 1.40 to 1.72 D, the minimum of its second moment refined by a
// parabola: within 0.02 D (one step). At f = 20000 px: at 3000 px the pixel
// cells' rounding of the 3-px best spot biases the minimum by 0.04 D.
TEST(HigherOrders, SphericalAberrationMovesTheBestSpotFocusByThirdOrderTheory) {
  const double c40 = 0.25, r_mm = 2;
  Eye e;
  e.pupil_mm = 2 * r_mm;
  e.refraction = {1.0, 0, 0};  // P = 1 D
  e.higher_order = Hoa(2 * r_mm, {{OsaIndex(4, 0), c40}});
  const PupilGrid grid = MakePupilGrid(20000);
  std::vector<double> D, size;
  for (double d = 1.40; d <= 1.7201; d += 0.02) {
    D.push_back(d);
    size.push_back(testing::MeasureSpread(RenderPointSpread(e, grid, d, 20000, 0)).mean_diameter);
  }
  const size_t k = std::min_element(size.begin(), size.end()) - size.begin();
  ASSERT_GT(k, 0u);
  ASSERT_LT(k + 1, D.size());
  const double a = size[k - 1], b = size[k], c = size[k + 1];
  const double best = D[k] + 0.02 * 0.5 * (a - c) / (a - 2 * b + c);
  const double expected = 1.0 + 4 * std::sqrt(5.0) * c40 / (r_mm * r_mm);
  std::printf(
      "[ SA focus ] least RMS spot at D = %.4f, third-order theory %.4f; Zernike-balanced focus 1.0000\n",
      best, expected);
  EXPECT_NEAR(best, expected, 0.02);
}

// The vertex of the least-squares parabola y = a + b x + c x^2 (OpenCV's SVD solve).
double ParabolaVertex(const std::vector<double>& x, const std::vector<double>& y) {
  cv::Mat A(static_cast<int>(x.size()), 3, CV_64F), Y(static_cast<int>(x.size()), 1, CV_64F), c;
  for (size_t i = 0; i < x.size(); ++i) {
    A.at<double>(int(i), 0) = 1;
    A.at<double>(int(i), 1) = x[i];
    A.at<double>(int(i), 2) = x[i] * x[i];
    Y.at<double>(int(i), 0) = y[i];
  }
  cv::solve(A, Y, c, cv::DECOMP_SVD);
  return -c.at<double>(1) / (2 * c.at<double>(2));
}

constexpr double kSaPupilRadiusMm = 2;

// Best focus of Zernike spherical aberration in wave optics (prysm), the
// through-focus figures of third-order theory (Mahajan, "Optical Imaging and
// Aberrations" I, sec. 8; Born & Wolf 9.4). With W = W040 rho^4 + W020 rho^2,
// Z(4,0) = sqrt(5) (6 rho^4 - 6 rho^2 + 1) carries W040 = 6 sqrt(5) c40 and
// W020 = -W040, and extra defocus delta = P - D (D) adds delta r^2 / 2 to
// W020, i.e. c(2,0) = delta r^2 / (4 sqrt(3)). The foci, as c(2,0) added to
// the Zernike expansion's own (c(2,0) = 0: the minimum-RMS wavefront):
//   paraxial (W020 = 0): c20 = +sqrt(15) c40;  marginal (W020 = -2 W040):
//   -sqrt(15) c40;  least RMS spot (W020 = -4/3 W040): -(sqrt(15) / 3) c40;
//   peak intensity (W020 = -W040): 0, midway between paraxial and marginal.
// (1) The wave PSF's second moment is the geometric one plus the pupil
// edge's diffraction term, which does not depend on W (see diffraction_test),
// so it is least at the least-RMS-spot focus, delta = -4 sqrt(5) c40 / r^2 =
// -0.559 D for c40 = 0.25 um over 4 mm. The edge term diverges, so it is
// measured in a window, and how much of the rings a window keeps does depend
// on the focus: the vertex of the least-squares parabola through prysm's
// windowed variance (9 foci 0.06 D apart, f = 10000 px) moves towards the
// theory as the window grows (measured -0.484, -0.532, -0.542 D at 40, 80,
// 118 px): it must approach monotonically and be within 0.03 D at 118 px.
// (2) The intensity at the centre, |int_0^1 exp(i k (W040 t^2 + W020 t))
// dt|^2 with t = rho^2, is symmetric under W020 -> -2 W040 - W020 (t -> 1 -
// t), so it is even in delta about the Zernike focus and, for c40 = 0.1 um
// (0.18 waves RMS), peaks there: prysm's sample at the centre (f = 60000 px,
// first zero 10 px; one sample per pixel, 301 px holding all but ~0.4 % of
// the energy) through focus in 0.04 D steps has its parabola's vertex within
// 0.005 D of 0 (measured +0.001), where the paraxial (+0.671 D) and
// least-RMS-spot (-0.224 D) foci lie far outside, and is even to 1 % of the
// peak (measured 0.26 %: the image is normalised to the energy it holds, and
// the two sides' PSFs lose different tails beyond it).
// Two tests, one per criterion.
TEST(HigherOrders, SphericalAberrationLeastMomentFocusMatchesPrysm) {
  const double r_mm = kSaPupilRadiusMm;
  {
    const double c40 = 0.25, f = 10000;
    const double spot = -4 * std::sqrt(5.0) * c40 / (r_mm * r_mm);
    std::vector<testing::PsfCase> cases;
    std::vector<double> delta;
    for (int i = -4; i <= 4; ++i) {
      delta.push_back(spot + 0.06 * i);
      cases.push_back({"SA", 2 * r_mm, delta.back(), 2 * r_mm, {{OsaIndex(4, 0), c40}}});
    }
    const std::vector<cv::Mat> ref =
        testing::PrysmPsfs(cases, std::vector<int>(cases.size(), 241), f, kLambdaNm, 3);
    double last_error = 1e30;
    for (const double window : {40.0, 80.0, 118.0}) {
      std::vector<double> variance;
      for (const cv::Mat& p : ref) variance.push_back(testing::WindowedRadialVariance(p, window));
      const double best = ParabolaVertex(delta, variance);
      std::printf(
          "[ SA focus, prysm ] window %3.0f px: least second moment at P - D = %+.4f D, least RMS spot "
          "theory %+.4f D\n",
          window, best, spot);
      EXPECT_LT(std::abs(best - spot), last_error) << window;
      last_error = std::abs(best - spot);
    }
    EXPECT_LT(last_error, 0.03);
  }
}

TEST(HigherOrders, SphericalAberrationPeakFocusMatchesPrysm) {
  const double r_mm = kSaPupilRadiusMm;
  {
    const double c40 = 0.1, f = 60000;
    std::vector<testing::PsfCase> cases;
    std::vector<double> delta, peak;
    for (int i = -3; i <= 3; ++i) {
      delta.push_back(0.04 * i);
      cases.push_back({"SA", 2 * r_mm, delta.back(), 2 * r_mm, {{OsaIndex(4, 0), c40}}});
    }
    const std::vector<cv::Mat> ref =
        testing::PrysmPsfs(cases, std::vector<int>(cases.size(), 301), f, kLambdaNm, 1);
    for (const cv::Mat& p : ref) peak.push_back(p.at<float>(150, 150));
    const double best = ParabolaVertex(delta, peak);
    std::printf(
        "[ SA focus, prysm ] peak intensity at P - D = %+.5f D (Zernike focus 0; paraxial %+.3f, least RMS "
        "spot %+.3f)\n",
        best, 12 * std::sqrt(5.0) * c40 / (r_mm * r_mm), -4 * std::sqrt(5.0) * c40 / (r_mm * r_mm));
    EXPECT_NEAR(best, 0, 0.005);
    double odd = 0;
    for (int i = 0; i < 3; ++i) {
      odd = std::max(odd, std::abs(peak[i] - peak[6 - i]) / peak[3]);
      EXPECT_NEAR(peak[i], peak[6 - i], 0.01 * peak[3]) << delta[i];
      EXPECT_LT(peak[i], peak[3]);
    }
    std::printf("[ SA focus, prysm ] centre intensity even about the Zernike focus to %.4f of the peak\n",
                odd);
  }
}

// The presets are the published numbers they cite (docs/model-choices.md,
// "Presets"): "young" is Salmon & van de Pol 2006's mean absolute Z(4,0),
// 0.13 um over 6.0 mm at 550 nm (J. Cataract Refract. Surg. 32:2064, the
// abstract: 2560 eyes of 1433 subjects, 10 laboratories; the other two
// largest modes there, Z(3,1) 0.14 and Z(3,3) 0.11 um, are mean absolute
// values of terms whose signed means are near zero, Thibos et al. 2002, so
// a mean eye leaves them out), and nothing else; its higher-order RMS is
// below their population's mean 0.33 um. "keratoconus" is vertical coma of
// 2.0 um over 6.0 mm, the middle of the coma-like RMS of grade I of Alio &
// Shabayek 2006 (1.5-2.5 um over 6 mm, J. Refract. Surg. 22:539). Stated
// over 6 mm as the sources are, so no conversion is needed; the simulated
// pupil's are by RescaleZernike (tested against Schwiegerling's closed form
// in eye_test), e.g. the young eye over 4 mm: c(4,0) = (2/3)^4 0.13 um.
TEST(HigherOrders, PresetsAreTheCitedValues) {
  const ZernikeWavefront young = *ZernikePreset("young"), kc = *ZernikePreset("keratoconus");
  EXPECT_EQ(young.pupil_mm, 6.0);
  EXPECT_EQ(young.coefficients_um, (std::map<int, double>{{OsaIndex(4, 0), 0.13}}));
  EXPECT_LT(HigherOrderRms(young), 0.33);
  EXPECT_EQ(kc.pupil_mm, 6.0);
  ASSERT_EQ(kc.coefficients_um.size(), 1u);
  const double coma = kc.coefficients_um.at(OsaIndex(3, -1));
  EXPECT_EQ(coma, -2.0);  // minus: an inferior cone (its flare points down, PresetsThroughTheCli)
  EXPECT_GE(std::abs(coma), 1.5);
  EXPECT_LE(std::abs(coma), 2.5);
  const ZernikeWavefront small = RescaleZernike(young, 4);
  EXPECT_NEAR(small.coefficients_um.at(OsaIndex(4, 0)), std::pow(4.0 / 6.0, 4) * 0.13, 1e-12);
  EXPECT_EQ(ZernikePreset("patient"), std::nullopt);
}

// ---------------------------------------------------------------- one wavefront everywhere

// `trace --sampling grid` equals `render --gather tree` with higher orders:
// the same rays (TraceEyeRays), the same cells; the equivalence tolerance of
// raytrace_test (float rounding of a few hundred terms, 1e-5). A synthetic
// scene with occluders at three depths and a strong coma that moves rays by
// up to 20 px.
TEST(HigherOrders, GridTraceEqualsTheTree) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<float> u(0.f, 1.f);
  cv::Mat color(90, 120, CV_32FC3), depth(90, 120, CV_32FC1, cv::Scalar(2.0));
  for (int y = 0; y < color.rows; ++y)
    for (int x = 0; x < color.cols; ++x) color.at<cv::Vec3f>(y, x) = {u(rng), u(rng), u(rng)};
  depth(cv::Rect(20, 20, 30, 30)).setTo(1.0 / 3.0);
  depth(cv::Rect(60, 45, 40, 30)).setTo(0.5);
  const RgbdScene scene = MakeScene(color, depth, 1000.0);
  Eye eye;
  eye.refraction = {1.0, 0.5, 30};
  eye.pupil_mm = 4;
  eye.higher_order = Hoa(6, {{OsaIndex(3, -1), -1.0}, {OsaIndex(3, 3), 0.4}, {OsaIndex(4, 0), 0.3}});
  RenderSettings rs = TreeSettings();
  rs.planes = 6;
  const cv::Mat tree = Render(scene, eye, rs).image;
  PlaneStackTracer tracer(scene, 6);
  TraceSettings ts;
  ts.planes = 6;
  ts.sampling = PupilSampling::kGrid;
  const cv::Mat traced = tracer.Trace(eye, ts);
  EXPECT_LT(testing::MaxAbsDiff(traced, tree), 1e-5);
  Eye plain = eye;
  plain.higher_order.reset();
  EXPECT_GT(testing::MaxAbsDiff(Render(scene, plain, rs).image, tree),
            0.05);  // the coma does change the image
}

// ---------------------------------------------------------------- the CLI

TEST(HigherOrders, PresetsThroughTheCli) {
  const fs::path dir = testing::TempDir("hoa_cli");
  const fs::path log = dir / "log.txt", out = dir / "k.png";
  ASSERT_EQ(
      testing::RunLgtsim("psf --zernike keratoconus --pupil 6 --diopters 1 --sphere 1 -o " + out.string(),
                         log.string()),
      0)
      << testing::ReadText(log);
  const std::string m = testing::ReadText(log);
  EXPECT_NE(
      m.find(
          "lgtsim: --zernike keratoconus: over 6.00 mm the second order is -0.000 +0.000 x 0.0 (clinical), "
          "higher orders RMS 2.0000 um (in the rays)"),
      std::string::npos)
      << m;
  // A preset has no second order, so it combines with --rx; a file with one does not.
  EXPECT_EQ(testing::RunLgtsim("psf --zernike young --pupil 4 --rx '-1.00' --diopters 1 -o " + out.string(),
                               log.string()),
            0)
      << testing::ReadText(log);
  EXPECT_NE(testing::ReadText(log).find("--zernike young: over 4.00 mm"), std::string::npos);
  { std::ofstream(dir / "eye.zer") << "pupil_mm 6\n4 1.0\n7 0.2\n"; }
  testing::ExpectRefused("psf --zernike " + (dir / "eye.zer").string() + " --rx '-1.00' --diopters 1 -o " +
                             (dir / "x.png").string(),
                         "has second-order terms", {dir / "x.png"}, log);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace lgtsim
