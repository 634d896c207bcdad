// core/spectacle_lens.h (the trial lens's optics, appendix A) and
// core/statistics.h (the median): exact values where the formula gives them,
// the parser's refusals.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <numbers>

#include "core/error.h"
#include "core/eye.h"
#include "core/spectacle_lens.h"
#include "core/statistics.h"

namespace lgtsim {
namespace {

// Formulas evaluated in double: 1e-15 relative is a few ulps.
constexpr double kUlps = 1e-15;

TEST(SpectacleLens, EquationFiveAndEffectivePower) {
  // +2.25 D at 54 mm: M = 1 / (1 - 0.1215), F_e = 2.25 M.
  const double m = SpectacleMagnification(2.25, 0.054);
  EXPECT_NEAR(m, 1 / 0.8785, kUlps);
  EXPECT_NEAR(EffectivePower(2.25, 0.054), 2.25 / 0.8785, kUlps);
  // A minus lens minifies, and at v = 0 nothing changes.
  EXPECT_LT(SpectacleMagnification(-3.0, 0.012), 1.0);
  EXPECT_EQ(SpectacleMagnification(-3.0, 0.0), 1.0);
  EXPECT_EQ(EffectivePower(-3.0, 0.0), -3.0);
  // Chromatic power: green (mu_y) is the nominal power, red less, blue more.
  EXPECT_EQ(ChromaticPower(1.0, kLensIndexYellow), 1.0);
  EXPECT_NEAR(ChromaticPower(1.0, kLensIndex[0]), (1.4998 - 1) / (1.5085 - 1), kUlps);
  EXPECT_GT(ChromaticPower(1.0, kLensIndex[2]), 1.0);
}

// The finite-distance magnification against an independent paraxial ray
// trace: a ray from the pupil's centre leaving at angle a reaches the lens
// at height v a, is bent by -F y, and travels d - v to the chart; the chart
// height it hits, over the height a d it hits without the lens, is 1 / M
// (angles seen from the pupil). Ray transfer matrices, no shared code.
TEST(SpectacleLens, MagnificationOfAChartAtFiniteDistance) {
  for (const double d : {0.5, 3.0, 7.0})
    for (const double f : {2.25, -2.5, 1.0}) {
      const double v = 0.054, a = 1e-3;
      const double y_lens = v * a, a_after = a - f * y_lens;
      const double y_chart = y_lens + (d - v) * a_after;
      const double m = (a * d) / y_chart;  // same chart point: seen at angle a d / y_chart times larger
      EXPECT_NEAR(SpectacleMagnification(f, v, d), m, 1e-12) << d << " m, " << f << " D";
      EXPECT_NEAR(VertexFromMagnification(m, f, d), v, 1e-12) << d << " m, " << f << " D";
    }
  // Infinity is eq. 5; at 7 m, fitting eq. 5 would give v short by ~v^2 / d.
  EXPECT_EQ(SpectacleMagnification(2.25, 0.054, std::numeric_limits<double>::infinity()),
            SpectacleMagnification(2.25, 0.054));
  const double v_eq5 = VertexFromMagnification(SpectacleMagnification(2.25, 0.054, 7.0), 2.25,
                                               std::numeric_limits<double>::infinity());
  EXPECT_NEAR(0.054 - v_eq5, 0.054 * 0.054 / 7, 0.02e-3);  // 0.42 mm, the 0.44 mm at 7 m
  EXPECT_TRUE(std::isnan(VertexFromMagnification(1.1, 0.0, 7.0)));
  // LensOpticsFor takes the distance into every channel's magnification.
  TrialLens lens;
  lens.sphere_D = 2.25;
  const LensOptics o = LensOpticsFor(lens, true, 3.0);
  EXPECT_EQ(o.mag_axis, SpectacleMagnification(2.25, 0.054, 3.0));
  EXPECT_EQ(o.mag_axis_c[2], SpectacleMagnification(ChromaticPower(2.25, kLensIndex[2]), 0.054, 3.0));
  EXPECT_EQ(o.nominal_axis_D, EffectivePower(2.25, 0.054));  // the defocus keeps eq. 5's M
  EXPECT_THROW(LensOpticsFor(lens, true, 0.05), Error);      // chart inside the lens
}

TEST(SpectacleLens, OpticsPerChannelAndMagnificationMap) {
  TrialLens lens;
  lens.sphere_D = -0.25, lens.cylinder_D = -2.25, lens.axis_deg = 69;
  const LensOptics o = LensOpticsFor(lens, true);
  EXPECT_EQ(o.mag_axis, SpectacleMagnification(-0.25, 0.054));
  EXPECT_EQ(o.mag_across, SpectacleMagnification(-2.5, 0.054));
  EXPECT_EQ(o.mag_axis_c[1], o.mag_axis);           // green is the nominal channel
  EXPECT_LT(o.mag_across_c[2], o.mag_across_c[0]);  // minus lens: blue minified more than red
  // The map magnifies along the axis direction (cos, -sin in image rows) by
  // M_axis and across by M_across, about the centre, which stays put.
  const cv::Point2d c(499.5, 349.5);
  const cv::Matx23d a = MagnificationMap(1.1, 0.9, 30, c);
  const double phi = 30 * std::acos(-1.0) / 180;
  const cv::Vec3d centre(c.x, c.y, 1), along(c.x + std::cos(phi), c.y - std::sin(phi), 1),
      across(c.x + std::sin(phi), c.y + std::cos(phi), 1);
  EXPECT_NEAR(cv::norm(a * centre - cv::Vec2d(c.x, c.y)), 0, 1e-12);
  EXPECT_NEAR(cv::norm(a * along - cv::Vec2d(c.x, c.y)), 1.1, 1e-12);
  EXPECT_NEAR(cv::norm(a * across - cv::Vec2d(c.x, c.y)), 0.9, 1e-12);
  EXPECT_EQ(MagnificationMap(1.1, 0.9, 30, cv::Size(1000, 700)), a);
}

TEST(SpectacleLens, TiltedLensFollowsMartinsFormulas) {
  // A +2.25 D sphere tilted 10 deg about the horizontal: S' = S (1 + sin^2 t
  // / (2 n)), C = S' tan^2 t along the tilt axis (1e-12: the same formula).
  const double t = 10 * std::numbers::pi / 180, n = kLensIndexYellow;
  const TrialLens s = TiltedLens(TrialLens{2.25, 0, 0}, 10, 0);
  const double sp = 2.25 * (1 + std::sin(t) * std::sin(t) / (2 * n));
  EXPECT_NEAR(s.sphere_D, sp, 1e-12);
  EXPECT_NEAR(s.cylinder_D, sp * std::tan(t) * std::tan(t), 1e-12);
  EXPECT_NEAR(s.axis_deg, 0, 1e-9);
  // A minus sphere about the vertical: a minus cylinder, axis 90.
  const TrialLens m = TiltedLens(TrialLens{-3, 0, 0}, 20, 90);
  EXPECT_NEAR(m.cylinder_D,
              -3 * (1 + std::pow(std::sin(0.349066), 2) / (2 * n)) * std::pow(std::tan(0.349066), 2), 1e-5);
  EXPECT_NEAR(m.axis_deg, 90, 1e-9);
  // A cylinder tilted about its own axis: the axis meridian keeps S', the
  // other meridian (S + C)' sec^2 t; the axis and the cylinder's sign kept.
  const TrialLens c = TiltedLens(TrialLens{-0.25, -2.25, 69}, 10, 69);
  const double k = 1 + std::sin(t) * std::sin(t) / (2 * n);
  EXPECT_NEAR(c.sphere_D, -0.25 * k, 1e-12);
  EXPECT_NEAR(c.sphere_D + c.cylinder_D, -2.5 * k / std::pow(std::cos(t), 2), 1e-12);
  EXPECT_NEAR(c.axis_deg, 69, 1e-9);
  // No tilt: the lens itself; an oblique tilt turns a cylinder's axis a little.
  const TrialLens z = TiltedLens(TrialLens{-0.25, -2.25, 69}, 0, 0);
  EXPECT_NEAR(z.sphere_D, -0.25, 1e-12);
  EXPECT_NEAR(z.cylinder_D, -2.25, 1e-12);
  EXPECT_NEAR(z.axis_deg, 69, 1e-9);
  const TrialLens o = TiltedLens(TrialLens{-0.25, -2.25, 69}, 10, 0);
  EXPECT_LT(o.cylinder_D, -2.25);
  EXPECT_NEAR(o.axis_deg, 69, 3);
  EXPECT_THROW(TiltedLens(TrialLens{1, 0, 0}, 70, 0), Error);
}

TEST(SpectacleLens, RefusesUnphysicalLenses) {
  TrialLens lens;
  lens.sphere_D = 1 / 0.054;  // focus at the pupil: 1 - v F = 0
  EXPECT_THROW(ValidateTrialLens(lens), Error);
  lens.sphere_D = 1, lens.axis_deg = 181;
  EXPECT_THROW(ValidateTrialLens(lens), Error);
  lens.axis_deg = 0, lens.transmission = 0;
  EXPECT_THROW(ValidateTrialLens(lens), Error);
}

TEST(SpectacleLens, OneParserForLensesAndPrescriptions) {
  const SphereCylinderAxis p = ParseSphereCylinderAxis("-0.25, -2.25 @ 69", "lens", "S C AXIS");
  EXPECT_EQ(p.sphere_D, -0.25);
  EXPECT_EQ(p.cylinder_D, -2.25);
  EXPECT_EQ(p.axis_deg, 69);
  EXPECT_EQ(ParseTrialLens("+1").cylinder_D, 0);
  EXPECT_THROW(ParseTrialLens("1 inf 20"), Error);
  EXPECT_THROW(ParseTrialLens("1 2 3 4"), Error);
  // The prescription goes through the same parser: its message names it.
  try {
    ParsePrescription("-1 -2");
    ADD_FAILURE() << "two numbers accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("prescription"), std::string::npos) << e.what();
  }
}

TEST(Statistics, MedianOfOddEvenAndNone) {
  EXPECT_EQ(Median({3, 1, 2}), 2);
  EXPECT_EQ(Median({4, 1, 3, 2}), 2.5);
  EXPECT_EQ(Median({7}), 7);
  EXPECT_TRUE(std::isnan(Median({})));
}

}  // namespace
}  // namespace lgtsim
