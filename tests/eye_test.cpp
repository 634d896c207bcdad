// The eye users bring from the clinic (issue 12): clinical axes as the wearer
// sees them (ISO 8429), power matrices, honest accommodation, the pupil from
// the light level, and the messages the CLI prints about each.
#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include <cmath>
#include <fstream>
#include <numbers>
#include <random>

#include "core/chromatic_eye.h"
#include "core/error.h"
#include "core/eye.h"
#include "core/image.h"
#include "core/pupil.h"
#include "core/pupil_model.h"
#include "core/scene.h"
#include "core/worn_lens.h"
#include "core/zernike.h"
#include "lgt/point_spread.h"
#include "lgt/render.h"
#include "test_util.h"
#include "validate/metrics.h"

namespace lgtsim {
namespace {

namespace fs = std::filesystem;

// Orientation (degrees, counter-clockwise on screen: x right, y up, in [0, 180))
// of the principal axis of an image's intensity distribution, from its second
// moments; `elongation` receives the ratio of the principal standard deviations.
double BlurOrientationDeg(const cv::Mat& gray, double* elongation = nullptr) {
  double m = 0, mx = 0, my = 0;
  for (int r = 0; r < gray.rows; ++r)
    for (int c = 0; c < gray.cols; ++c) {
      const double w = gray.at<float>(r, c);
      m += w, mx += w * c, my += w * -r;  // y up
    }
  mx /= m, my /= m;
  double sxx = 0, sxy = 0, syy = 0;
  for (int r = 0; r < gray.rows; ++r)
    for (int c = 0; c < gray.cols; ++c) {
      const double w = gray.at<float>(r, c) / m, dx = c - mx, dy = -r - my;
      sxx += w * dx * dx, sxy += w * dx * dy, syy += w * dy * dy;
    }
  const double mean = (sxx + syy) / 2, rad = std::hypot((sxx - syy) / 2, sxy);
  if (elongation) *elongation = std::sqrt((mean + rad) / std::max(mean - rad, 1e-12));
  const double deg = 0.5 * std::atan2(2 * sxy, sxx - syy) * 180 / std::numbers::pi;
  return std::fmod(deg + 180.0, 180.0);
}

double AxisDistanceDeg(double a, double b) {
  const double d = std::fmod(std::abs(a - b), 180.0);
  return std::min(d, 180.0 - d);
}

cv::Mat Gray(const cv::Mat& color) {
  cv::Mat g;
  cv::extractChannel(color, g, 1);
  return g;
}

// ---------------------------------------------------------------- axis

TEST(ClinicalAxis, Iso8429IsMirroredInTheWearersView) {
  EXPECT_DOUBLE_EQ(DisplayAxisFromClinical(0), 0);
  EXPECT_DOUBLE_EQ(DisplayAxisFromClinical(180), 0);
  EXPECT_DOUBLE_EQ(DisplayAxisFromClinical(90), 90);
  EXPECT_DOUBLE_EQ(DisplayAxisFromClinical(45), 135);
  EXPECT_DOUBLE_EQ(DisplayAxisFromClinical(86), 94);  // Table 2, row 1
  EXPECT_DOUBLE_EQ(DisplayAxisFromClinical(DisplayAxisFromClinical(20)), 20);
  EXPECT_THROW(DisplayAxisFromClinical(181), Error);
  const Refraction r = ParsePrescription("-0.50 -1.00 x 20");
  EXPECT_DOUBLE_EQ(r.sphere_D, 0.5);
  EXPECT_DOUBLE_EQ(r.cylinder_D, 1.0);
  EXPECT_DOUBLE_EQ(r.axis_deg, 160);
  EXPECT_THROW(ParsePrescription("-1 -1 x 190"), Error);
}

// "plano -2.00 x 45" (TABO): the eye is 2 D myopic in the 135-deg meridian as
// seen facing the wearer, emmetropic at 45. A far point blurs into a line in
// the myopic meridian: 135 deg seen from outside, i.e. 45 deg (up and to the
// right) in the wearer's view. The old pass-through convention put it at 135.
TEST(ClinicalAxis, ObliqueCylinderBlurLineHasTheWearersOrientation) {
  Eye e;
  e.refraction = ParsePrescription("0.00 -2.00 x 45");
  e.pupil_mm = 4;
  const cv::Mat psf = RenderPointSpread(e, MakePupilGrid(314), 0.001, 1000);
  double elongation = 0;
  const double deg = BlurOrientationDeg(psf, &elongation);
  // The line is f A C = 8 px long and about one cell wide: the lattice's cell
  // rounding leaves it within a few degrees of 45 (a tolerance of 3 deg still
  // separates it from the mirrored 135 by 87 deg).
  EXPECT_LT(AxisDistanceDeg(deg, 45), 3.0) << deg;
  EXPECT_GT(elongation, 3.0);
}

// The same through the executable: a rendered image of one white point 1 km
// away, and `lgtsim psf`, both with an oblique --rx.
TEST(ClinicalAxis, RenderedPointAndPsfCommandAgree) {
  const fs::path dir = testing::TempDir("eye_axis");
  cv::Mat color = cv::Mat::zeros(41, 41, CV_32FC3), depth(41, 41, CV_32FC1, cv::Scalar(1000.0));
  color.at<cv::Vec3f>(20, 20) = cv::Vec3f(1, 1, 1);
  WriteImage((dir / "c.exr").string(), color, false);
  WriteImage((dir / "d.exr").string(), depth, false);
  // "0.00 -2.00 x 30": myopic in the 120 meridian seen from outside -> 60 for the wearer.
  // "-2.00 +2.00 x 60" (plus cylinder; = "0.00 -2.00 x 150"): myopic at 60 outside -> 120.
  for (const auto& [rx, wearer_deg] :
       {std::pair{std::string("0.00 -2.00 x 30"), 60.0}, std::pair{std::string("-2.00 +2.00 x 60"), 120.0}}) {
    const fs::path out = dir / "r.exr", psf = dir / "p.exr";
    ASSERT_EQ(testing::RunLgtsim("render --color " + (dir / "c.exr").string() + " --depth " +
                                 (dir / "d.exr").string() + " --focal-px 1000 --pupil 4 --rx \"" + rx +
                                 "\" -o " + out.string()),
              0);
    EXPECT_LT(AxisDistanceDeg(BlurOrientationDeg(Gray(ReadColor(out.string()))), wearer_deg), 3.0) << rx;
    ASSERT_EQ(testing::RunLgtsim("psf --distance 1000 --pupil 4 --rx \"" + rx + "\" -o " + psf.string()), 0);
    EXPECT_LT(AxisDistanceDeg(BlurOrientationDeg(Gray(ReadColor(psf.string()))), wearer_deg), 3.0) << rx;
  }
}

// The trial lens follows the same rule: `capture --axis 45` is the axis marked
// on the trial frame, and the modelled camera behind it sees 135 (its truth
// JSON records the lens as the camera sees it).
TEST(ClinicalAxis, TrialLensAxisIsMirroredForTheCamera) {
  const fs::path dir = testing::TempDir("eye_trial");
  ASSERT_EQ(
      testing::RunLgtsim("chart --width 300 --height 220 --focal-px 1500 -o " + (dir / "chart.png").string()),
      0);
  const fs::path log = dir / "log.txt";
  ASSERT_EQ(testing::RunLgtsim("capture --chart " + (dir / "chart.png").string() +
                                   " --cylinder -1 --axis 45 -o " + (dir / "cap.jpg").string(),
                               log.string()),
            0);
  const std::string truth = testing::ReadText(dir / "cap_truth.json");
  const size_t lens = truth.find("\"lens\"");
  ASSERT_NE(lens, std::string::npos) << truth;
  const size_t axis = truth.find("\"axis_deg\"", lens);
  ASSERT_NE(axis, std::string::npos);
  EXPECT_NEAR(std::stod(truth.substr(truth.find(':', axis) + 1)), 135.0, 1e-9);
  EXPECT_NE(testing::ReadText(log).find("x 45 (135 on screen)"), std::string::npos) << testing::ReadText(log);
}

// ---------------------------------------------------------------- power matrices

TEST(PowerMatrix, RoundTripsAndPlusMinusCylinderFormsAgree) {
  std::mt19937 rng(12);
  std::uniform_real_distribution<double> power(-8, 8), axis(0, 180);
  for (int i = 0; i < 200; ++i) {
    const Refraction r{power(rng), power(rng), axis(rng)};
    const PowerMatrix a = ToPowerMatrix(r), b = ToPowerMatrix(Transposed(r));
    EXPECT_NEAR(a.xx, b.xx, 1e-12);
    EXPECT_NEAR(a.xy, b.xy, 1e-12);
    EXPECT_NEAR(a.yy, b.yy, 1e-12);
    const PowerMatrix c = ToPowerMatrix(FromPowerMatrix(a));
    EXPECT_NEAR(a.xx, c.xx, 1e-12);
    EXPECT_NEAR(a.xy, c.xy, 1e-12);
    EXPECT_NEAR(a.yy, c.yy, 1e-12);
    EXPECT_GE(FromPowerMatrix(a).cylinder_D, 0);
  }
}

// Two +1.00 D cylinders with axes 45 deg apart, against the closed form of
// obliquely crossed cylinders (Thompson's formulas): C = sqrt(C1^2 + C2^2 +
// 2 C1 C2 cos 2(a2 - a1)) = sqrt(2), S = (C1 + C2 - C) / 2, and for equal
// cylinders the resultant axis bisects theirs. Tolerance: double rounding.
TEST(PowerMatrix, ObliqueCylindersCombineByThompsonsFormula) {
  const PowerMatrix sum = ToPowerMatrix({0, 1, 0}) + ToPowerMatrix({0, 1, 45});
  const Refraction r = FromPowerMatrix(sum);
  const double c = std::sqrt(1 + 1 + 2 * std::cos(2 * 45 * std::numbers::pi / 180));
  EXPECT_NEAR(r.cylinder_D, c, 1e-12);
  EXPECT_NEAR(r.sphere_D, (1 + 1 - c) / 2, 1e-12);
  EXPECT_NEAR(r.axis_deg, 22.5, 1e-9);  // the resultant axis bisects equal cylinders' axes
}

// ---------------------------------------------------------------- accommodation

TEST(Accommodation, PlanSaysWhatIsLeftAtTheTarget) {
  // Age 60: amplitude 0.5 D; 0.4 m needs 2.5 D: 2 D left (the target is nearer than the eye can focus).
  const AccommodationPlan near = PlanAccommodation({0, 0, 0}, 0.4, HofstetterAmplitude(60));
  EXPECT_NEAR(near.needed_D, 2.5, 1e-12);
  EXPECT_NEAR(near.accommodation_D, 0.5, 1e-12);
  EXPECT_NEAR(near.target_defocus_D, 2.0, 1e-12);
  EXPECT_FALSE(near.reached());
  // A 2 D myope cannot relax to 3 m: 1/3 - 2 D left (the target is beyond the far point).
  const AccommodationPlan far = PlanAccommodation({2, 0, 0}, 3.0, -1);
  EXPECT_NEAR(far.accommodation_D, 0, 1e-12);
  EXPECT_NEAR(far.target_defocus_D, 1.0 / 3 - 2, 1e-12);
  // Reachable: nothing left.
  const AccommodationPlan ok = PlanAccommodation({0.5, 1.0, 0}, 0.5, -1);
  EXPECT_NEAR(ok.accommodation_D, 1.0, 1e-12);
  EXPECT_TRUE(ok.reached());
}

class EyeMessages : public ::testing::Test {
 protected:
  fs::path dir = testing::TempDir("eye_msg");
  std::string Run(const std::string& args, int expected_status = 0) {
    const fs::path log = dir / "log.txt";
    EXPECT_EQ(testing::RunLgtsim(args, log.string()), expected_status) << args;
    return testing::ReadText(log);
  }
  std::string Psf(const std::string& eye) {
    return Run("psf --diopters 0.5 " + eye + " -o " + (dir / "p.png").string());
  }
  static bool Has(const std::string& text, const std::string& needle) {
    return text.find(needle) != std::string::npos;
  }
};

TEST_F(EyeMessages, TargetNearerThanTheAmplitudeAllows) {
  const std::string m = Psf("--age 60 --focus 0.4");
  EXPECT_TRUE(Has(m,
                  "lgtsim: warning: cannot focus at 0.400 m: it needs 2.500 D of accommodation, beyond the "
                  "amplitude 0.500 D at age 60 (Hofstetter); 2.000 D of defocus remains at the target"))
      << m;
  EXPECT_FALSE(Has(m, "to focus at")) << m;  // not the old "accommodation 0.500 D to focus at 0.400 m"
}

TEST_F(EyeMessages, TargetBeyondTheFarPoint) {
  const std::string m = Psf("--sphere 2 --focus 3");
  EXPECT_TRUE(
      Has(m, "lgtsim: warning: cannot focus at 3.000 m: the relaxed eye focuses at 2.000 D (0.500 m)"))
      << m;
  EXPECT_TRUE(Has(m, "1.667 D of defocus remains at the target")) << m;
}

TEST_F(EyeMessages, ReachableTargetStatesTheAccommodation) {
  const std::string m = Psf("--sphere 0.5 --focus 1 --age 30");
  EXPECT_TRUE(Has(m, "lgtsim: accommodation 0.500 D to focus at 1.000 m")) << m;
  EXPECT_FALSE(Has(m, "warning")) << m;
}

TEST_F(EyeMessages, ClampedAccommodationIsSaid) {
  const std::string m = Psf("--accommodation 3 --age 60");
  EXPECT_TRUE(Has(m,
                  "lgtsim: warning: --accommodation 3.000 D is beyond the amplitude 0.500 D at age 60 "
                  "(Hofstetter); using 0.500 D"))
      << m;
  const std::string a = Psf("--accommodation 3 --amplitude 2");
  EXPECT_TRUE(Has(a, "--accommodation 3.000 D is beyond the --amplitude 2.000 D; using 2.000 D")) << a;
  EXPECT_FALSE(Has(Psf("--accommodation 1 --amplitude 2"), "warning"));
}

// The render's --stats carry the same facts as the message.
TEST_F(EyeMessages, RenderStatsCarryTheTargetDefocus) {
  cv::Mat color(20, 30, CV_32FC3, cv::Scalar(0.5, 0.5, 0.5)), depth(20, 30, CV_32FC1, cv::Scalar(0.4));
  WriteImage((dir / "c.exr").string(), color, false);
  WriteImage((dir / "d.exr").string(), depth, false);
  const std::string common = "render --color " + (dir / "c.exr").string() + " --depth " +
                             (dir / "d.exr").string() + " --hfov 60 --stats -o " + (dir / "o.exr").string();
  const std::string s = Run(common + " --age 60 --focus 0.4");
  EXPECT_TRUE(Has(s, "accommodation_D 0.500000\n")) << s;
  EXPECT_TRUE(Has(s, "target_defocus_D 2.000000\n")) << s;
  EXPECT_TRUE(Has(s, "target_reached 0\n")) << s;
  const std::string c = Run(common + " --accommodation 3 --age 60");
  EXPECT_TRUE(Has(c, "accommodation_requested_D 3.000000\naccommodation_clamped 1\n")) << c;
}

// ---------------------------------------------------------------- pupil

// Hand calculation from W&Y 2012 eq. 21 (python, double precision):
// L = 100 cd/m^2, 60-deg field (a = 900 pi deg^2), two eyes: F = 282743.3,
// (F/846)^0.41 = 10.8357, D_SD = 7.75 - 5.75 * 10.8357 / 12.8357 = 2.895953 mm;
// age 60: + (60 - 28.58) (0.02132 - 0.009562 * 2.895953) = 2.695773 mm;
// L = 1, one eye (M = 0.1), age 45: 5.710908 mm. Tolerance 1e-6 mm: the hand
// values are rounded to 6 decimals.
TEST(PupilModel, WatsonYellottMatchesTheHandCalculation) {
  PupilLight l;
  l.luminance_cd_m2 = 100;
  EXPECT_NEAR(WatsonYellottPupil(l), 2.895953, 1e-6);
  l.age_years = 60;
  EXPECT_NEAR(WatsonYellottPupil(l), 2.695773, 1e-6);
  l.luminance_cd_m2 = 1, l.eyes = 1, l.age_years = 45;
  EXPECT_NEAR(WatsonYellottPupil(l), 5.710908, 1e-6);
  // Limits of Stanley & Davies' form: 7.75 mm in the dark, 2 mm in bright light.
  EXPECT_NEAR(StanleyDaviesPupil(1e-12), 7.75, 1e-3);
  EXPECT_NEAR(StanleyDaviesPupil(1e30), 2.0, 1e-3);
  l.luminance_cd_m2 = 0;
  EXPECT_THROW(WatsonYellottPupil(l), Error);
}

TEST_F(EyeMessages, AutoPupilIsPrintedAndUsed) {
  const std::string m = Psf("--pupil auto --luminance 100 --age 60");
  EXPECT_TRUE(Has(m, "lgtsim: --pupil auto: 2.70 mm at 100 cd/m^2 over a 60 deg field, age 60")) << m;
  EXPECT_FALSE(Has(m, "warning")) << m;
  // 0.5 D at f = 1000 px, pupil 2.695773 mm: blur 1.35 px.
  EXPECT_TRUE(Has(m, "blur diameter 1.35 px")) << m;
}

TEST_F(EyeMessages, PupilOutsideTwoToEightMillimetresIsWarned) {
  EXPECT_TRUE(Has(Psf("--pupil 1.5"),
                  "lgtsim: warning: pupil 1.50 mm is outside the usual range of a human pupil "
                  "(2 to 8 mm)"));
  EXPECT_TRUE(Has(Psf("--pupil 9"), "lgtsim: warning: pupil 9.00 mm is outside"));
  EXPECT_FALSE(Has(Psf("--pupil 8"), "warning"));
  const std::string dark = Psf("--pupil auto --luminance 0.001 --age 10");
  EXPECT_TRUE(Has(dark, "--pupil auto: 8.42 mm")) << dark;
  EXPECT_TRUE(Has(dark, "lgtsim: warning: pupil 8.42 mm is outside")) << dark;
  EXPECT_TRUE(Has(dark, "age 10 is extrapolated")) << dark;
}

TEST_F(EyeMessages, AutoPupilNeedsALuminance) {
  testing::ExpectRefused("psf --diopters 0.5 --pupil auto -o " + (dir / "x.png").string(),
                         "lgtsim: --pupil auto needs --luminance", {dir / "x.png"}, dir / "log.txt");
  testing::ExpectRefused("psf --diopters 0.5 --pupil 4 --luminance 10 -o " + (dir / "x.png").string(),
                         "--luminance is used only with --pupil auto", {dir / "x.png"}, dir / "log.txt");
  testing::ExpectRefused("psf --diopters 0.5 --pupil wide -o " + (dir / "x.png").string(),
                         "--pupil must be a diameter in mm or 'auto'", {dir / "x.png"}, dir / "log.txt");
  EXPECT_EQ(testing::RunLgtsim("psf --diopters 0.5 --pupil auto -o " + (dir / "x.png").string()), 2);
}

// ---------------------------------------------------------------- wearing a correction

// Effective power F / (1 - v F) per principal meridian, combined as matrices:
// a sphere lens adds F_e I; the residual of an eye and its full correction is
// zero to rounding, with an oblique cylinder and at any vertex distance.
TEST(WornLens, EffectivePowerPerMeridianAndFullCorrection) {
  const TrialLens minus8 = WornLensFromPrescription("-8.00", 0.012);
  const PowerMatrix m = EffectivePowerMatrix(minus8);
  EXPECT_NEAR(m.xx, -8 / (1 + 0.096), 1e-12);
  EXPECT_NEAR(m.yy, -8 / (1 + 0.096), 1e-12);
  EXPECT_NEAR(m.xy, 0, 1e-12);
  const Refraction eye = ParsePrescription("-3.00 -1.50 x 30");
  for (double v : {0.0, 0.012, 0.02}) {
    const Refraction r = ResidualRefraction(eye, FullCorrection(eye, v));
    EXPECT_NEAR(r.sphere_D, 0, 1e-12) << v;
    EXPECT_NEAR(r.cylinder_D, 0, 1e-12) << v;
  }
  // A contact lens with the prescription as written is the full correction.
  const Refraction contact = ResidualRefraction(eye, WornLensFromPrescription("-3.00 -1.50 x 30", 0));
  EXPECT_NEAR(contact.sphere_D, 0, 1e-12);
  EXPECT_NEAR(contact.cylinder_D, 0, 1e-12);
  // The same lens turned to the unmirrored axis (150 as written = 30 on screen)
  // leaves a crossed-cylinder residual: the lens follows the same ISO 8429 rule.
  const Refraction wrong = ResidualRefraction(eye, WornLensFromPrescription("-3.00 -1.50 x 150", 0));
  EXPECT_GT(wrong.cylinder_D, 2.5);
}

// A near point through the lens, by hand: D = 2.5 (0.4 m), F = +2.5, v = 12 mm:
// at the lens 1/(0.4 - 0.012) = 2.5773196 D, after it 0.0773196 D, seen from
// the eye 0.0773196 / (1 + 0.012 * 0.0773196) = 0.0772479 D. Tolerance 1e-6 D
// (hand rounding). At v = 0 the depth is unchanged; far points stay far, with
// the lens's longitudinal magnification dD*/dD = 1 / (1 - v F)^2 at D = 0.
TEST(WornLens, NearPointsThroughTheLens) {
  EXPECT_NEAR(DioptersThroughLens(2.5, 2.5, 0.012), 0.0772479, 1e-6);
  const TrialLens reading = WornLensFromPrescription("+2.50", 0.012);
  EXPECT_NEAR(RenderDiopters(2.5, reading), 0.0772479 + 2.5 / (1 - 0.03), 1e-6);
  EXPECT_NEAR(RenderDiopters(1e-9, reading) / 1e-9, 1 / (0.97 * 0.97), 1e-6);
  EXPECT_DOUBLE_EQ(RenderDiopters(2.5, WornLensFromPrescription("+2.50", 0)), 2.5);
}

// The image map is eq. 5 per meridian, the calibration's formula
// (core/spectacle_lens.h's SpectacleMagnification, which calibration/residuals.h
// fits): its eigenvalues are 1 / (1 - v F) along phi and phi + 90 to 1e-6
// (observed: double rounding, ~1e-16).
TEST(WornLens, MagnificationIsTheCalibrationsFormula) {
  const TrialLens lens = WornLensFromPrescription("-4.00 -2.00 x 30", 0.012);  // phi = 150 on screen
  const cv::Matx23d map = WornLensMagnificationMap(lens, cv::Size(741, 500));
  const double phi = 150 * std::numbers::pi / 180;
  const cv::Vec2d u(std::cos(phi), -std::sin(phi)), w(std::sin(phi), std::cos(phi));  // image rows down
  const cv::Matx22d A(map(0, 0), map(0, 1), map(1, 0), map(1, 1));
  const cv::Vec2d au = A * u, aw = A * w;
  EXPECT_NEAR(au.dot(u), 1 / (1 - 0.012 * -4.0), 1e-6);
  EXPECT_NEAR(aw.dot(w), 1 / (1 - 0.012 * -6.0), 1e-6);
  EXPECT_NEAR(au.dot(w), 0, 1e-6);
  EXPECT_NEAR(au.dot(u), SpectacleMagnification(-4.0, 0.012), 1e-12);
  // The centre of view stays put.
  EXPECT_NEAR(map(0, 0) * 370 + map(0, 1) * 249.5 + map(0, 2), 370, 1e-9);
}

// The scene seen through a lens is a new scene: the input stays as it was
// (its pixels were overwritten, the copy's headers sharing them), and seeing
// through the same lens twice gives the same scene exactly.
TEST(WornLens, SeeingThroughALensLeavesTheInputAlone) {
  cv::Mat colour(48, 64, CV_32FC3), depth(48, 64, CV_32FC1);
  cv::RNG rng(3);
  rng.fill(colour, cv::RNG::UNIFORM, 0.0, 1.0);
  rng.fill(depth, cv::RNG::UNIFORM, 0.5, 4.0);
  const RgbdScene input = MakeScene(colour, depth, 80);
  const cv::Mat colour0 = input.color.clone(), depth0 = input.depth_m.clone();
  const TrialLens lens = WornLensFromPrescription("-3.00 -1.00 x 20", 0.012);
  const RgbdScene once = SceneThroughLens(input, lens), twice = SceneThroughLens(input, lens);
  EXPECT_EQ(cv::norm(input.color, colour0, cv::NORM_INF), 0);
  EXPECT_EQ(cv::norm(input.depth_m, depth0, cv::NORM_INF), 0);
  EXPECT_NE(once.color.data, input.color.data);
  EXPECT_GT(cv::norm(once.color, colour0, cv::NORM_INF), 0);  // the lens does change what is seen
  EXPECT_EQ(cv::norm(once.color, twice.color, cv::NORM_INF), 0);
  EXPECT_EQ(cv::norm(once.depth_m, twice.depth_m, cv::NORM_INF), 0);
}

// Full correction, spectacles at 12 mm (oblique astigmat, the lens from
// FullCorrection) and the prescription as a contact lens: the far Motorcycle
// (depths x 1000, 1-2 km) looks as sharp as to an emmetrope looking through
// the same lens, SSIM >= 0.999 (the bound); the bare eye does not.
TEST(WornLens, FullCorrectionSeesFarObjectsSharp) {
  SceneOptions o;
  o.depth_scale = 1000;
  const RgbdScene far = LoadMiddlebury(testing::MotorcycleDir(), o);
  const Refraction astigmat = ParsePrescription("-3.00 -1.50 x 30");
  RenderSettings rs;
  rs.window = cv::Rect(200, 120, 320, 240);
  for (const TrialLens& lens :
       {FullCorrection(astigmat, 0.012), WornLensFromPrescription("-3.00 -1.50 x 30", 0)}) {
    const RgbdScene seen = SceneThroughLens(far, lens);
    Eye wearer, emmetrope, bare;
    wearer.refraction = ResidualRefraction(astigmat, lens);
    bare.refraction = astigmat;
    const cv::Mat sharp = EncodeEightBit(Render(seen, emmetrope, rs).image);
    const double ssim = Compare(sharp, EncodeEightBit(Render(seen, wearer, rs).image)).ssim;
    const double bare_ssim = Compare(sharp, EncodeEightBit(Render(seen, bare, rs).image)).ssim;
    std::fprintf(stderr, "v = %.3f m: SSIM corrected %.6f, bare eye %.4f\n", lens.vertex_m, ssim, bare_ssim);
    EXPECT_GE(ssim, 0.999) << lens.vertex_m;
    EXPECT_LT(bare_ssim, 0.9) << lens.vertex_m;
  }
}

// The same through the executable: --wearing as a contact lens against the
// emmetrope's render, scored by `lgtsim compare`.
TEST(WornLens, ContactLensThroughTheCli) {
  const fs::path dir = testing::TempDir("eye_wear");
  const std::string scene =
      "--scene " + testing::MotorcycleDir() + " --depth-scale 1000 --crop 200,120,320,240 ";
  ASSERT_EQ(testing::RunLgtsim("render " + scene + "-o " + (dir / "e.png").string()), 0);
  ASSERT_EQ(testing::RunLgtsim("render " + scene +
                               "--rx \"-3.00 -1.50 x 30\" --wearing \"-3.00 -1.50 x 30\" "
                               "--vertex-mm 0 -o " +
                               (dir / "w.png").string()),
            0);
  const ImageComparison c =
      Compare(ReadEightBit((dir / "e.png").string()), ReadEightBit((dir / "w.png").string()));
  EXPECT_GE(c.ssim, 0.999);
}

// A presbyope (age 60, amplitude 0.5 D) with +2.50 reading glasses at 12 mm
// focuses 0.4 m (0.077 D of accommodation through the lens) and sees it sharp;
// without them 2 D remain.
TEST_F(EyeMessages, ReadingGlassesBringTheTargetIntoReach) {
  const std::string m =
      Run("psf --distance 0.4 --age 60 --focus 0.4 --wearing \"+2.50\" -o " + (dir / "p.png").string());
  EXPECT_TRUE(Has(m, "lgtsim: wearing +2.50 +0.00 x 0 at 12 mm")) << m;
  EXPECT_TRUE(Has(m, "lgtsim: accommodation 0.077 D to focus at 0.400 m")) << m;
  EXPECT_TRUE(Has(m, "blur diameter 0.00 px along the axis, 0.00 px across")) << m;
  EXPECT_FALSE(Has(m, "warning")) << m;
  const std::string bare = Run("psf --distance 0.4 --age 60 --focus 0.4 -o " + (dir / "p.png").string());
  EXPECT_TRUE(Has(bare, "2.000 D of defocus remains at the target")) << bare;
}

// A -8 D (ocular) myope in the spectacles that correct it at 12 mm
// (F = -8 / (1 - 0.096) = -8.85 D) sees the world minified by
// 1 / (1 - v F) = 1 - v e = 0.904: two far points 300 px
// apart come out 300 M apart. Tolerance 0.05 px: the centroids of blurred,
// bilinearly resampled dots.
TEST(WornLens, MinusEightSpectaclesMinify) {
  const fs::path dir = testing::TempDir("eye_minify");
  cv::Mat color = cv::Mat::zeros(201, 401, CV_32FC3), depth(201, 401, CV_32FC1, cv::Scalar(1000.0));
  for (int x : {50, 350}) cv::circle(color, cv::Point(x, 100), 4, cv::Scalar(1, 1, 1), cv::FILLED);
  WriteImage((dir / "c.exr").string(), color, false);
  WriteImage((dir / "d.exr").string(), depth, false);
  const TrialLens lens = FullCorrection(Refraction{8, 0, 0}, 0.012);
  char wearing[64];
  std::snprintf(wearing, sizeof wearing, "%.9f", lens.sphere_D);
  const fs::path out = dir / "o.exr";
  ASSERT_EQ(testing::RunLgtsim("render --color " + (dir / "c.exr").string() + " --depth " +
                               (dir / "d.exr").string() + " --focal-px 1000 --sphere 8 --wearing " + wearing +
                               " -o " + out.string()),
            0);
  const cv::Mat g = Gray(ReadColor(out.string()));
  auto centroid_x = [&](int x0, int x1) {
    double m = 0, mx = 0;
    for (int r = 0; r < g.rows; ++r)
      for (int c = x0; c < x1; ++c) m += g.at<float>(r, c), mx += g.at<float>(r, c) * c;
    return mx / m;
  };
  const double M = 1 / (1 - 0.012 * lens.sphere_D);
  EXPECT_NEAR(M, 0.904, 1e-12);
  const double spacing = centroid_x(200, 401) - centroid_x(0, 200);
  std::fprintf(stderr, "measured spacing %.4f px, expected %.4f px\n", spacing, 300 * M);
  EXPECT_NEAR(spacing, 300 * M, 0.05);
}

// ---------------------------------------------------------------- chromatic aberration

// dS_c = q / (lambda_c - c) - q / (0.555 - c), Thibos et al. 1992; by hand
// (python, double): R (611 nm) -0.262180, G (549 nm) +0.033291, B (464 nm)
// +0.676655 D. Tolerance 1e-6 D (hand rounding). The formula's zero is at
// c + q / p = 0.589987 um, the sodium line their refractions were referred to.
TEST(Lca, ChannelDefocusIsThibosFormula) {
  const auto d = ChannelChromaticDefocus();
  EXPECT_NEAR(d[0], -0.262180, 1e-6);
  EXPECT_NEAR(d[1], 0.033291, 1e-6);
  EXPECT_NEAR(d[2], 0.676655, 1e-6);
  EXPECT_NEAR(ChromaticDifferenceOfRefraction(0.589987), 0, 1e-5);
  EXPECT_NEAR(ChromaticDefocus(kLcaReferenceWavelengthUm), 0, 1e-15);
  Eye e;
  e.refraction = {1.0, -0.5, 30};
  const Eye blue = ChannelEye(e, 2);
  EXPECT_NEAR(blue.refraction.sphere_D, 1.0 + 0.676655, 1e-6);
  EXPECT_EQ(blue.refraction.cylinder_D, -0.5);
  EXPECT_EQ(blue.refraction.axis_deg, 30);
  EXPECT_THROW(ChromaticDifferenceOfRefraction(0.2), Error);
}

// psf --lca: each channel's blur is f A |dS_c| for an eye focused on the point
// (f = 1000 px, A = 4 mm): R 1.05, G 0.13, B 2.71 px.
TEST_F(EyeMessages, LcaPsfStatesEachChannelsBlur) {
  const std::string m = Run("psf --diopters 1 --accommodation 1 --lca -o " + (dir / "p.exr").string());
  EXPECT_TRUE(Has(m, "--lca: the eye's chromatic defocus R -0.262 D, G +0.033 D, B +0.677 D")) << m;
  EXPECT_TRUE(Has(m, "--lca R: blur diameter 1.05 px")) << m;
  EXPECT_TRUE(Has(m, "--lca G: blur diameter 0.13 px")) << m;
  EXPECT_TRUE(Has(m, "--lca B: blur diameter 2.71 px")) << m;
  const cv::Mat psf = ReadColor((dir / "p.exr").string());
  ASSERT_EQ(psf.channels(), 3);
}

// A black/white vertical edge at 2 m, the eye focused on it (at 555 nm):
// with --lca, blue (0.68 D of defocus, 2.7 px blur) spreads across the edge
// and red (0.26 D, 1.0 px) hardly does, so the dark side gets a blue fringe
// and the bright side a red-yellow one; without it the channels are equal.
// Expected at the columns next to the edge, from the tree's rounded cell
// offsets: about 0.27 of blue's rays cross one column, under 0.01 of red's
// (measured: tree 0.287 / 0.003; the default footprint gather, whose
// box-filtered planes spread every channel a little, 0.279 / 0.113); the
// bound 0.1 on the difference leaves room for either gather.
TEST(Lca, BlackWhiteEdgeGetsColourFringes) {
  const fs::path dir = testing::TempDir("eye_lca");
  cv::Mat color = cv::Mat::zeros(21, 81, CV_32FC3), depth(21, 81, CV_32FC1, cv::Scalar(2.0));
  color(cv::Rect(40, 0, 41, 21)).setTo(cv::Scalar(1, 1, 1));
  WriteImage((dir / "c.exr").string(), color, false);
  WriteImage((dir / "d.exr").string(), depth, false);
  const std::string common = "render --color " + (dir / "c.exr").string() + " --depth " +
                             (dir / "d.exr").string() + " --focal-px 1000 --pupil 4 --focus 2 ";
  ASSERT_EQ(testing::RunLgtsim(common + "--lca -o " + (dir / "lca.exr").string()), 0);
  ASSERT_EQ(testing::RunLgtsim(common + "-o " + (dir / "plain.exr").string()), 0);
  const cv::Mat lca = ReadColor((dir / "lca.exr").string()), plain = ReadColor((dir / "plain.exr").string());
  auto at = [](const cv::Mat& m, int col) { return m.at<cv::Vec3f>(10, col); };
  const cv::Vec3f dark = at(lca, 39), bright = at(lca, 40);
  std::fprintf(stderr, "dark side RGB %.3f %.3f %.3f, bright side %.3f %.3f %.3f\n", dark[0], dark[1],
               dark[2], bright[0], bright[1], bright[2]);
  EXPECT_GT(dark[2] - dark[0], 0.1);      // blue fringe on the dark side
  EXPECT_GT(bright[0] - bright[2], 0.1);  // blue missing on the bright side
  for (int col : {5, 75}) {               // far from the edge: neutral
    EXPECT_NEAR(at(lca, col)[0], at(lca, col)[2], 1e-6) << col;
  }
  double max_plain_fringe = 0;
  for (int col = 0; col < 81; ++col)
    max_plain_fringe = std::max<double>(max_plain_fringe, std::abs(at(plain, col)[0] - at(plain, col)[2]));
  EXPECT_EQ(max_plain_fringe, 0.0);
}

// ---------------------------------------------------------------- Zernike (second order)

TEST(Zernike, OsaIndexRoundTrips) {
  EXPECT_EQ(OsaIndex(2, 0), 4);
  EXPECT_EQ(OsaIndex(2, -2), 3);
  EXPECT_EQ(OsaIndex(4, 0), 12);
  for (int j = 0; j <= 65; ++j) EXPECT_EQ(OsaIndex(OsaOrders(j).first, OsaOrders(j).second), j) << j;
}

// Prescription -> second-order Zernike -> prescription, minus-cylinder forms
// over several pupils and axes: 1e-9 D and deg (the bound; observed
// ~1e-14). A plus-cylinder input comes back as its minus-cylinder transpose.
TEST(Zernike, LowOrderRoundTripsToOneNanoDiopter) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> sph(-10, 10), cyl(-6, -0.01), axis(0, 179.9), pupil(2, 8);
  for (int i = 0; i < 500; ++i) {
    const SphereCylinder rx{sph(rng), cyl(rng), axis(rng)};
    const SphereCylinder back = PrescriptionFromZernike(ZernikeFromPrescription(rx, pupil(rng)));
    EXPECT_NEAR(back.sphere_D, rx.sphere_D, 1e-9);
    EXPECT_NEAR(back.cylinder_D, rx.cylinder_D, 1e-9);
    EXPECT_NEAR(back.axis_deg, rx.axis_deg, 1e-9);
  }
  const SphereCylinder plus = PrescriptionFromZernike(ZernikeFromPrescription({-2.0, +1.0, 30}, 5));
  EXPECT_NEAR(plus.sphere_D, -1.0, 1e-9);
  EXPECT_NEAR(plus.cylinder_D, -1.0, 1e-9);
  EXPECT_NEAR(plus.axis_deg, 120, 1e-9);
  // By hand: c(2,0) = +1 um over 6 mm is M = -4 sqrt(3) / 9 = -0.769800 D (myopia).
  ZernikeWavefront w;
  w.pupil_mm = 6;
  w.coefficients_um[4] = 1.0;
  EXPECT_NEAR(PrescriptionFromZernike(w).sphere_D, -0.769800, 1e-6);
}

// Pupil rescaling against the closed form worked out from the polynomials
// (as in Schwiegerling 2002): c'(2,0) = eps^2 [c(2,0) - sqrt(15) (1 - eps^2)
// c(4,0)], c'(4,0) = eps^4 c(4,0); and against evaluating the wavefront
// itself at a point. Tolerance 1e-12 um (double rounding).
TEST(Zernike, RescalingMatchesTheClosedForm) {
  ZernikeWavefront w;
  w.pupil_mm = 6;
  w.coefficients_um = {{4, 0.3}, {12, 0.1}, {3, -0.05}, {7, 0.2}};
  const double eps = 4.0 / 6.0;
  const ZernikeWavefront s = RescaleZernike(w, 4);
  EXPECT_NEAR(s.coefficients_um.at(4), eps * eps * (0.3 - std::sqrt(15.0) * (1 - eps * eps) * 0.1), 1e-12);
  EXPECT_NEAR(s.coefficients_um.at(12), std::pow(eps, 4) * 0.1, 1e-12);
  EXPECT_NEAR(s.coefficients_um.at(3), eps * eps * -0.05, 1e-12);
  // Coma (3,-1) at j = 7 feeds tilt (1,-1) at j = 1: c'(1,-1) = 2 sqrt(2) (eps^3 - eps) c(3,-1) ... checked
  // through the wavefront: W(rho = 1 on the small pupil) equals W(rho = eps on the large one) along y.
  auto coma = [](double rho) {
    return std::sqrt(8.0) * (3 * rho * rho * rho - 2 * rho);
  };                                               // Z(3,-1) at theta = 90
  auto tilt = [](double rho) { return 2 * rho; };  // Z(1,-1) at theta = 90
  const double big = 0.2 * coma(eps);
  const double small = s.coefficients_um.at(7) * coma(1) + s.coefficients_um.at(1) * tilt(1);
  EXPECT_NEAR(small, big, 1e-12);
  EXPECT_THROW(RescaleZernike(w, 7), Error);
}

TEST(Zernike, WearersViewMirrorsOddAndSineTerms) {
  ZernikeWavefront w;
  w.pupil_mm = 5;
  w.coefficients_um = {{3, 0.1}, {5, 0.2}, {7, 0.3}, {8, 0.4}, {12, 0.5}};
  const ZernikeWavefront v = ToWearersView(w);
  EXPECT_EQ(v.coefficients_um.at(3), -0.1);  // (2,-2): oblique astigmatism flips
  EXPECT_EQ(v.coefficients_um.at(5), 0.2);   // (2,2)
  EXPECT_EQ(v.coefficients_um.at(7), 0.3);   // (3,-1): vertical coma stays
  EXPECT_EQ(v.coefficients_um.at(8), -0.4);  // (3,1): horizontal coma flips
  EXPECT_EQ(v.coefficients_um.at(12), 0.5);  // spherical aberration
  EXPECT_EQ(ToWearersView(v).coefficients_um, w.coefficients_um);
}

// --zernike through the CLI: the second order over the simulated pupil gives
// the eye, the higher orders' RMS is stated; bad files are refused.
TEST_F(EyeMessages, ZernikeFileGivesTheSecondOrderAndStatesTheHigherOrders) {
  const fs::path f = dir / "eye.zer";
  {
    std::ofstream o(f);
    o << "# an aberrometer export\npupil_mm 6\n4 1.0\n12 0.1\n";
  }
  const std::string m = Psf("--zernike " + f.string() + " --pupil 6");
  EXPECT_TRUE(Has(m,
                  "lgtsim: --zernike: over 6.00 mm the second order is -0.770 +0.000 x 0.0 (clinical), "
                  "higher orders RMS 0.1000 um (in the rays)"))
      << m;
  const std::string small = Psf("--zernike " + f.string() + " --pupil 4");
  // c'(2,0) = (4/9) (1 - sqrt(15) (5/9) 0.1) = 0.348835 um over 4 mm: M = -4 sqrt(3) 0.348835 / 4 = -0.604.
  EXPECT_TRUE(Has(small, "over 4.00 mm the second order is -0.604")) << small;
  testing::ExpectRefused(
      "psf --diopters 0.5 --zernike " + f.string() + " --pupil 7 -o " + (dir / "x.png").string(),
      "larger than the 6.00 mm", {dir / "x.png"}, dir / "log.txt");
  {
    std::ofstream o(dir / "bad.zer");
    o << "pupil_mm 6\n4 1.0\n4 2.0\n";
  }
  testing::ExpectRefused(
      "psf --diopters 0.5 --zernike " + (dir / "bad.zer").string() + " -o " + (dir / "x.png").string(),
      "index 4 given twice", {dir / "x.png"}, dir / "log.txt");
}

}  // namespace
}  // namespace lgtsim
