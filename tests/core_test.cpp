#include <OpenImageIO/imageio.h>
#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <opencv2/core.hpp>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <iterator>
#include <limits>
#include <random>
#include <set>

#include <sys/wait.h>
#include <unistd.h>

#include "core/error.h"
#include "core/eye.h"
#include "core/image.h"
#include "core/planes.h"
#include "core/pupil.h"
#include "core/scene.h"
#include "core/sha256.h"
#include "core/threads.h"
#include "test_util.h"

namespace lgtsim {
namespace {

TEST(PupilGrid, RadiusTenGives317Rays) {
  const PupilGrid g = MakePupilGrid(314);
  EXPECT_EQ(g.radius_steps, 10);
  EXPECT_EQ(g.count(), 317);
  EXPECT_EQ(MakePupilGrid(317).count(), 317);
  EXPECT_EQ(MakePupilGrid(1).count(), 1);
  EXPECT_EQ(MakePupilGrid(5).count(), 5);
  for (auto [x, y] : g.points) EXPECT_LE(x * x + y * y, 1.0 + 1e-12);
  EXPECT_THROW(MakePupilGrid(0), Error);
}

TEST(PupilGrid, IsCentredAndSymmetric) {
  const PupilGrid g = MakePupilGrid(317);
  double sx = 0, sy = 0;
  for (auto [x, y] : g.points) {
    sx += x;
    sy += y;
  }
  EXPECT_NEAR(sx, 0, 1e-12);
  EXPECT_NEAR(sy, 0, 1e-12);
}

TEST(StratifiedPupil, UniformOverDiscAndReproducible) {
  // Mean radius^2 of a uniform disc is 1/2; 64 strata x 200 pixels = 12800
  // samples: the standard error of the mean of r^2 (var 1/12) is 0.0026, so
  // 0.01 is about 4 sigma.
  double r2 = 0;
  int n = 0;
  for (uint64_t px = 0; px < 200; ++px)
    for (auto [x, y] : StratifiedPupil(64, 7, px)) {
      EXPECT_LE(x * x + y * y, 1.0 + 1e-12);
      r2 += x * x + y * y;
      ++n;
    }
  EXPECT_NEAR(r2 / n, 0.5, 0.01);
  EXPECT_EQ(StratifiedPupil(16, 3, 42), StratifiedPupil(16, 3, 42));
  EXPECT_NE(StratifiedPupil(16, 3, 42), StratifiedPupil(16, 3, 43));
  EXPECT_NE(StratifiedPupil(16, 3, 42), StratifiedPupil(16, 4, 42));
}

TEST(PupilGrid, CountsMatchBruteForceAndLimitsHold) {
  for (int n = 0; n <= 60; ++n) {
    int brute = 0;
    for (int j = -n; j <= n; ++j)
      for (int i = -n; i <= n; ++i) brute += i * i + j * j <= n * n;
    EXPECT_EQ(LatticePointsInDisc(n), brute) << n;
  }
  // The largest grid is found at once (the search was O(n^3)), its count near the request.
  const PupilGrid g = MakePupilGrid(kMaxPupilRays);
  EXPECT_NEAR(g.count(), kMaxPupilRays, 2500);
  EXPECT_THROW(MakePupilGrid(kMaxPupilRays + 1), Error);
  EXPECT_THROW(MakePupilGrid(0), Error);
}

TEST(StratifiedPupil, LargeCountsUseEveryStratumOnce) {
  // spp = 65536 = 256^2: start + i * stride passes 2^31 (it overflowed int and
  // doubled some strata). Each stratum of the square holds exactly one point.
  const int k = 256, spp = k * k;
  const std::vector<DiscPoint> pts = StratifiedPupil(spp, 1, 12345);
  ASSERT_EQ(static_cast<int>(pts.size()), spp);
  std::vector<int> hits(spp, 0);
  for (const auto& [x, y] : pts) {
    // The inverse of Shirley-Chiu's concentric map.
    const double r = std::hypot(x, y);
    double phi = std::atan2(y, x);
    if (phi < -M_PI / 4) phi += 2 * M_PI;
    double a, b;
    if (phi < M_PI / 4)
      a = r, b = phi * 4 / M_PI * r;
    else if (phi < 3 * M_PI / 4)
      b = r, a = -(phi - M_PI / 2) * 4 / M_PI * r;
    else if (phi < 5 * M_PI / 4)
      a = -r, b = (phi - M_PI) * 4 / M_PI * -r;
    else
      b = -r, a = (phi - 3 * M_PI / 2) * 4 / M_PI * r;
    const int cx = std::clamp(static_cast<int>((a + 1) / 2 * k), 0, k - 1);
    const int cy = std::clamp(static_cast<int>((b + 1) / 2 * k), 0, k - 1);
    ++hits[cy * k + cx];
  }
  EXPECT_EQ(*std::max_element(hits.begin(), hits.end()), 1);
  EXPECT_THROW(StratifiedPupil(kMaxPupilRays + 1, 1, 0), Error);
}

TEST(Refraction, PrescriptionIsNegatedError) {
  const Refraction r = ParsePrescription("-0.50 -1.00 x 20");
  EXPECT_DOUBLE_EQ(r.sphere_D, 0.5);
  EXPECT_DOUBLE_EQ(r.cylinder_D, 1.0);
  EXPECT_DOUBLE_EQ(r.axis_deg, 160);  // clinical 20 (ISO 8429) is 160 in the wearer's view
  EXPECT_DOUBLE_EQ(ParsePrescription("+1.25").sphere_D, -1.25);
  EXPECT_THROW(ParsePrescription("minus one"), Error);
  EXPECT_THROW(ParsePrescription("-1 -2"), Error);
}

TEST(Refraction, TransposedFormHasSameMeridians) {
  const Refraction a{1.0, 3.0, 20.0};
  const Refraction b = Transposed(a);
  EXPECT_DOUBLE_EQ(b.sphere_D, 4.0);
  EXPECT_DOUBLE_EQ(b.cylinder_D, -3.0);
  EXPECT_DOUBLE_EQ(b.axis_deg, 110.0);
}

TEST(Eye, AccommodationTargetsLeastConfusionAndClamps) {
  const Refraction r{0.5, 1.0, 0};
  // 1/0.5 - (0.5 + 0.5) = 1.0 D
  EXPECT_NEAR(AccommodationFor(r, 0.5, -1), 1.0, 1e-12);
  EXPECT_NEAR(AccommodationFor(r, 0.5, 0.25), 0.25, 1e-12);
  EXPECT_NEAR(AccommodationFor(r, 10.0, -1), 0.0, 1e-12);  // beyond the far point: relaxed
  EXPECT_NEAR(HofstetterAmplitude(40), 6.5, 1e-12);
  EXPECT_THROW(AccommodationFor(r, 0.0, -1), Error);
}

TEST(Eye, RaysFollowEquationsOneToThree) {
  Eye e;
  e.refraction = {1.0, 2.0, 90.0};
  e.pupil_mm = 4;
  // Pupil point (1, 0) in the axis frame: along phi = 90 deg, i.e. display +y.
  const auto rays = TraceEyeRays(e, {{1.0, 0.0}});
  EXPECT_NEAR(rays[0].px, 0.0, 1e-15);
  EXPECT_NEAR(rays[0].py, 0.002, 1e-15);
  EXPECT_NEAR(rays[0].sx, 0.0, 1e-15);
  EXPECT_NEAR(rays[0].sy, -0.002 * 1.0, 1e-15);  // power along the axis is S
  // At D = S + a the ray meets the axis: offset 0.
  const CellOffset c = CellAt(rays[0], 1.0, 1000);
  EXPECT_EQ(c.dx, 0);
  EXPECT_EQ(c.dy, 0);
  // At D = 3: angle p D + s = 0.002 * 3 - 0.002 = 0.004 rad up -> 4 px up = row -4.
  EXPECT_EQ(CellAt(rays[0], 3.0, 1000).dy, -4);
  Eye bad = e;
  bad.pupil_mm = 0;
  EXPECT_THROW(ValidateEye(bad), Error);
  bad = e;
  bad.refraction.axis_deg = 200;
  EXPECT_THROW(ValidateEye(bad), Error);
}

TEST(DepthPlanes, EvenlySpacedInDioptersNearestFirst) {
  const DepthPlanes p(2.0, 0.5, 4);
  ASSERT_EQ(p.count(), 4);
  EXPECT_DOUBLE_EQ(p.diopters(0), 2.0);
  EXPECT_DOUBLE_EQ(p.diopters(3), 0.5);
  EXPECT_EQ(p.Nearest(1.76), 0);
  EXPECT_EQ(p.Nearest(1.74), 1);
  EXPECT_EQ(p.Nearest(0.1), 3);
  const DepthPlanes one(2.0, 2.0, 14);
  EXPECT_EQ(one.count(), 1);
  EXPECT_THROW(DepthPlanes(2, 1, 0), Error);
}

TEST(Srgb, RoundTrips) {
  for (float v : {0.0f, 0.002f, 0.04f, 0.2f, 0.5f, 1.0f}) EXPECT_NEAR(LinearToSrgb(SrgbToLinear(v)), v, 1e-6);
  EXPECT_NEAR(SrgbToLinear(0.5f), 0.21404f, 1e-5);
}

TEST(Scene, FillTakesTheBackgroundSide) {
  // A hole between a 1 m occluder and a 3 m background takes the background.
  cv::Mat depth = (cv::Mat_<float>(1, 6) << 1, 1, NAN, INFINITY, 3, 3);
  EXPECT_EQ(FillInvalidDepth(depth), 2);
  EXPECT_FLOAT_EQ(depth.at<float>(0, 2), 3.0f);
  EXPECT_FLOAT_EQ(depth.at<float>(0, 3), 3.0f);
  // A row with no valid pixel is filled from its column; a hole at the image
  // edge from its one valid side.
  cv::Mat grid = (cv::Mat_<float>(3, 3) << 2, 0, 5, NAN, NAN, NAN, 2, 2, 2);
  EXPECT_EQ(FillInvalidDepth(grid), 4);
  EXPECT_FLOAT_EQ(grid.at<float>(0, 1), 5.0f);
  EXPECT_FLOAT_EQ(grid.at<float>(1, 0), 2.0f);
  EXPECT_FLOAT_EQ(grid.at<float>(1, 1), 5.0f);
  EXPECT_FLOAT_EQ(grid.at<float>(1, 2), 5.0f);
  cv::Mat none = (cv::Mat_<float>(1, 2) << NAN, -1);
  EXPECT_THROW(FillInvalidDepth(none), Error);
}

TEST(Scene, MakeSceneRefusesMismatchAndBadDepth) {
  cv::Mat color(4, 4, CV_32FC3, cv::Scalar::all(0.5));
  EXPECT_THROW(MakeScene(color, cv::Mat(4, 5, CV_32FC1, cv::Scalar(1)), 100), Error);
  EXPECT_THROW(MakeScene(color, cv::Mat(4, 4, CV_32FC1, cv::Scalar(NAN)), 100), Error);
  SceneOptions strict;
  strict.invalid = InvalidDepth::kError;
  cv::Mat holes(4, 4, CV_32FC1, cv::Scalar(1));
  holes.at<float>(1, 1) = 0;
  EXPECT_THROW(MakeScene(color, holes, 100, strict), Error);
  EXPECT_EQ(MakeScene(color, holes, 100).filled_pixels, 1);
}

TEST(Middlebury, LoadsMotorcycleWithKnownDepthRange) {
  const RgbdScene s = LoadMiddlebury(testing::MotorcycleDir());
  EXPECT_EQ(s.width(), 741);
  EXPECT_EQ(s.height(), 500);
  EXPECT_DOUBLE_EQ(s.focal_px, 994.978);
  EXPECT_EQ(s.filled_pixels, 27226);  // the provenance note's count of inf disparities
  double zmin, zmax;
  cv::minMaxLoc(s.depth_m, &zmin, &zmax);
  // The data's README: 2.11 to 5.02 m. Tolerance 0.01 m = the README's rounding.
  EXPECT_NEAR(zmin, 2.11, 0.01);
  EXPECT_NEAR(zmax, 5.02, 0.01);
}

TEST(Middlebury, DepthRowsMatchColourRows) {
  // Orientation: depth edges must line up with colour edges. Correlate the
  // vertical gradient magnitudes of colour and depth; flipping the depth map
  // upside down (the PFM storage order) must correlate much worse.
  const RgbdScene s = LoadMiddlebury(testing::MotorcycleDir());
  cv::Mat grey;
  cv::extractChannel(s.color, grey, 1);
  auto grad_y = [](const cv::Mat& m) {
    cv::Mat g(m.rows - 1, m.cols, CV_32F);
    for (int y = 0; y + 1 < m.rows; ++y)
      for (int x = 0; x < m.cols; ++x)
        g.at<float>(y, x) = std::abs(m.at<float>(y + 1, x) - m.at<float>(y, x));
    return g;
  };
  cv::Mat depth_flipped;
  cv::flip(s.depth_m, depth_flipped, 0);
  const cv::Mat gc = grad_y(grey), gd = grad_y(s.depth_m), gf = grad_y(depth_flipped);
  auto corr = [](const cv::Mat& a, const cv::Mat& b) {
    cv::Scalar ma, sa, mb, sb;
    cv::meanStdDev(a, ma, sa);
    cv::meanStdDev(b, mb, sb);
    return cv::mean((a - ma[0]).mul(b - mb[0]))[0] / (sa[0] * sb[0]);
  };
  const double upright = corr(gc, gd), flipped = corr(gc, gf);
  EXPECT_GT(upright, 0.1);
  EXPECT_GT(upright, 3 * std::abs(flipped));
}

TEST(Middlebury, MissingFolderOrFileIsAnError) {
  EXPECT_THROW(LoadMiddlebury("/nonexistent/scene"), Error);
  const auto dir = testing::TempDir("mb_missing");
  EXPECT_THROW(LoadMiddlebury(dir.string()), Error);
}

TEST(Middlebury, BadNumberInCalibrationIsNamed) {
  const auto dir = testing::TempDir("calib");
  std::ofstream(dir / "calib.txt")
      << "cam0=[994.978 0 311.193; 0 994.978 254.877; 0 0 1]\ndoffs=abc\nbaseline=193\n";
  try {
    ReadMiddleburyCalib((dir / "calib.txt").string());
    FAIL() << "accepted doffs=abc";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("doffs must be a number, got 'abc'"), std::string::npos) << e.what();
  }
}

TEST(DepthSources, EachKindGivesMetres) {
  // 1/Z in diopters, disparity for baseline 100 mm, f 500 px, doffs 10 px,
  // and inverse values v with 1/Z = 0.25 v + 0.1, of the same depths 0.5..4 m.
  const std::vector<double> z = {0.5, 1.0, 2.0, 4.0};
  cv::Mat metric(1, 4, CV_32FC1), diopters(1, 4, CV_32FC1), disparity(1, 4, CV_32FC1),
      inverse(1, 4, CV_32FC1);
  for (int i = 0; i < 4; ++i) {
    metric.at<float>(i) = static_cast<float>(z[i] * 1000);
    diopters.at<float>(i) = static_cast<float>(1 / z[i]);
    disparity.at<float>(i) = static_cast<float>(100 * 500 / (z[i] * 1000) - 10);
    inverse.at<float>(i) = static_cast<float>((1 / z[i] - 0.1) / 0.25);
  }
  DepthEncoding mm;
  mm.units = DepthUnits::kMillimetres;
  DepthEncoding dio;
  dio.kind = DepthKind::kDiopters;
  DepthEncoding disp;
  disp.kind = DepthKind::kDisparity;
  disp.baseline_mm = 100, disp.disparity_focal_px = 500, disp.doffs_px = 10;
  DepthEncoding inv;
  inv.kind = DepthKind::kInverse;
  inv.scale = 0.25, inv.shift = 0.1;
  DepthEncoding anchored;
  anchored.kind = DepthKind::kInverse;
  anchored.anchors = {{0, 0, 0.5}, {3, 0, 4.0}};
  // The values are floats: 1e-6 relative is a few float roundings.
  for (const auto& [values, e] : std::vector<std::pair<cv::Mat, DepthEncoding>>{
           {metric, mm}, {diopters, dio}, {disparity, disp}, {inverse, inv}, {inverse, anchored}}) {
    const cv::Mat d = DepthFromValues(values, e, "test");
    for (int i = 0; i < 4; ++i) EXPECT_NEAR(d.at<float>(i), z[i], 1e-6 * z[i]) << Name(e.kind) << " " << i;
  }
  const auto [a, b] = InverseDepthThroughAnchors(inverse, anchored.anchors, "test");
  EXPECT_NEAR(a, 0.25, 1e-6);
  EXPECT_NEAR(b, 0.1, 1e-6);
  // Values no encoding turns into a distance become unknown (+inf).
  cv::Mat bad = (cv::Mat_<float>(1, 3) << -1.0f, -0.4f, std::nanf(""));  // -0.4: 1/Z = 0 for inv
  for (const DepthEncoding& e : {dio, inv})
    for (int i = 0; i < 3; ++i) EXPECT_TRUE(std::isinf(DepthFromValues(bad, e, "t").at<float>(i))) << i;
  cv::Mat minus_doffs = (cv::Mat_<float>(1, 1) << -10.0f);  // d + doffs = 0
  EXPECT_TRUE(std::isinf(DepthFromValues(minus_doffs, disp, "t").at<float>(0)));
  // Refusals: anchors at the same value, outside the map, a half-given encoding.
  DepthEncoding same = anchored;
  same.anchors = {{1, 0, 1.0}, {1, 0, 2.0}};
  EXPECT_THROW(DepthFromValues(inverse, same, "t"), Error);
  same.anchors = {{9, 0, 1.0}, {1, 0, 2.0}};
  EXPECT_THROW(DepthFromValues(inverse, same, "t"), Error);
  DepthEncoding half = inv;
  half.shift.reset();
  EXPECT_THROW(DepthFromValues(inverse, half, "t"), Error);
  DepthEncoding nobase = disp;
  nobase.baseline_mm = 0;
  EXPECT_THROW(DepthFromValues(disparity, nobase, "t"), Error);
  EXPECT_EQ(ParseDepthKind("disparity"), DepthKind::kDisparity);
  EXPECT_THROW(ParseDepthKind("log"), Error);
}

TEST(DepthSources, FocalLengthFromEachWay) {
  FocalSpec f;
  f.focal_px = 800;
  EXPECT_EQ(ResolveFocalPx(f, 640), 800);
  f = {};
  f.hfov_deg = 90;
  EXPECT_NEAR(ResolveFocalPx(f, 640), 320, 1e-9);
  f = {};
  f.view_distance_m = 0.6, f.pixel_pitch_mm = 0.25;  // 0.25 mm pixels at 60 cm: 2400 px per radian
  EXPECT_NEAR(ResolveFocalPx(f, 640), 2400, 1e-9);
  f = {};
  f.pixels_per_degree = 60;  // 60 px per degree at the centre: f = 60 * 180 / pi
  EXPECT_NEAR(ResolveFocalPx(f, 640), 3437.746770784939, 1e-9);
  f.focal_px = 100;  // two ways at once
  EXPECT_THROW(ResolveFocalPx(f, 640), Error);
  f = {};
  f.view_distance_m = 0.6;  // a distance without a pitch
  EXPECT_THROW(ResolveFocalPx(f, 640), Error);
  EXPECT_THROW(ResolveFocalPx({}, 640), Error);
}

TEST(Scene, ImplausibleDepthsAreRefused) {
  const cv::Mat color(4, 4, CV_32FC3, cv::Scalar(0.5, 0.5, 0.5));
  EXPECT_THROW(MakeScene(color, cv::Mat(4, 4, CV_32FC1, cv::Scalar(0.002)), 100),
               Error);  // metres read as mm
  EXPECT_NO_THROW(MakeScene(color, cv::Mat(4, 4, CV_32FC1, cv::Scalar(0.3)), 100));
  SceneOptions tiny;
  tiny.depth_scale = 1e-30;
  EXPECT_THROW(MakeScene(color, cv::Mat(4, 4, CV_32FC1, cv::Scalar(2.0)), 100, tiny), Error);
}

// EncodeEightBit's table (core/image.cpp) against the per-value formula
// EightBitCode, exactly: every float within 4096 bit patterns of each of the
// 255 steps of the code (where a one-ulp difference of powf could matter),
// 2^20 random values, and the special values. Away from the steps the code is
// the same over whole ranges that powf's sub-ulp error cannot cross.
TEST(ImageIo, EncodeEightBitTableEqualsTheFormula) {
  std::vector<float> v;
  uint32_t from = 0;
  for (int k = 1; k < 256; ++k) {
    uint32_t lo = from, hi = 0x7f7fffffu;
    while (lo < hi) {
      const uint32_t mid = lo + (hi - lo) / 2;
      if (EightBitCode(std::bit_cast<float>(mid)) >= k)
        hi = mid;
      else
        lo = mid + 1;
    }
    from = lo;
    for (uint32_t b = lo > 4096 ? lo - 4096 : 0; b < lo + 4096; ++b) v.push_back(std::bit_cast<float>(b));
  }
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> u(-0.1f, 1.5f);
  for (int i = 0; i < (1 << 20); ++i) v.push_back(u(rng));
  const float inf = std::numeric_limits<float>::infinity(), nan = std::numeric_limits<float>::quiet_NaN();
  for (float x : {0.0f, -0.0f, 1.0f, 1e-45f, -1e-45f, 1e30f, -1e30f, 3.4e38f, inf, -inf, nan, -nan})
    v.push_back(x);
  const cv::Mat linear(1, static_cast<int>(v.size()), CV_32FC1, v.data());
  const cv::Mat codes = EncodeEightBit(linear);
  int mismatches = 0;
  for (size_t i = 0; i < v.size(); ++i)
    mismatches += codes.at<uchar>(0, static_cast<int>(i)) != EightBitCode(v[i]);
  EXPECT_EQ(mismatches, 0) << "of " << v.size();
}

TEST(ImageIo, DeclaredSizesAreCheckedBeforeReading) {
  const auto dir = testing::TempDir("probe");
  const auto pfm = (dir / "huge.pfm").string(), trunc = (dir / "trunc.pfm").string();
  std::ofstream(pfm, std::ios::binary) << "Pf\n100000 100000\n-1.0\n" << std::string(64, '\0');
  std::ofstream(trunc, std::ios::binary) << "Pf\n100 100\n-1.0\n" << std::string(400, '\0');
  for (const auto& [path, needle] : {std::pair{pfm, "over the limit"}, std::pair{trunc, "truncated"}}) {
    try {
      ReadRaw(path);
      FAIL() << path;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  }
  WriteImage((dir / "ok.jpg").string(), cv::Mat(32, 32, CV_32FC3, cv::Scalar(0.2, 0.4, 0.6)));
  std::ifstream in(dir / "ok.jpg", std::ios::binary);
  std::string jpeg((std::istreambuf_iterator<char>(in)), {});
  std::ofstream(dir / "cut.jpg", std::ios::binary) << jpeg.substr(0, jpeg.size() - 40);
  EXPECT_NO_THROW(ReadColor((dir / "ok.jpg").string()));
  EXPECT_THROW(ReadColor((dir / "cut.jpg").string()), Error);
}

TEST(Sha256, PublishedTestVectors) {
  // FIPS 180-4 examples (NIST CSRC "SHA256.pdf") and the million-'a' message.
  EXPECT_EQ(Sha256Hex(""), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
  EXPECT_EQ(Sha256Hex("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  EXPECT_EQ(Sha256Hex("abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq"),
            "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1");
  EXPECT_EQ(Sha256Hex(std::string(1000000, 'a')),
            "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0");
  Sha256 pieces;  // fed in uneven pieces across block boundaries
  const std::string msg = std::string(200, 'x') + "abc";
  for (size_t i = 0; i < msg.size(); i += 7)
    pieces.Update(msg.data() + i, std::min<size_t>(7, msg.size() - i));
  EXPECT_EQ(pieces.HexDigest(), Sha256Hex(msg));
}

TEST(ImageIo, PfmAndNpyWrittenByLgtsimReadBack) {
  const auto dir = testing::TempDir("pfm_npy");
  cv::Mat rgb(5, 7, CV_32FC3), grey(5, 7, CV_32FC1);
  for (int y = 0; y < 5; ++y)
    for (int x = 0; x < 7; ++x) {
      rgb.at<cv::Vec3f>(y, x) = {0.1f * x, 0.25f * y, 3.5f + x * y};  // float values beyond [0, 1] kept
      grey.at<float>(y, x) = 1.0f + y * 10 + x;
    }
  for (const cv::Mat& m : {rgb, grey}) {
    const std::string pfm = (dir / "a.pfm").string(), npy = (dir / "a.npy").string();
    WriteImage(pfm, m);
    WriteImage(npy, m);
    // OpenImageIO reads our PFM (it undoes the bottom-to-top rows): exactly the values.
    EXPECT_EQ(testing::MaxAbsDiff(ReadRaw(pfm), m), 0);
    EXPECT_EQ(testing::MaxAbsDiff(ReadNpy(npy), m), 0);
    // The bytes: PFM's first stored row is the image's last; .npy's header is 64-byte aligned.
    const std::string bytes = testing::ReadText(pfm);
    const std::string head = std::string(m.channels() == 3 ? "PF" : "Pf") + "\n7 5\n-1.0\n";
    ASSERT_EQ(bytes.substr(0, head.size()), head);
    float first;
    std::memcpy(&first, bytes.data() + head.size(), 4);
    EXPECT_EQ(first, m.ptr<float>(4)[0]);
    const std::string n = testing::ReadText(npy);
    EXPECT_EQ(n.substr(0, 8), std::string("\x93NUMPY\x01\x00", 8));
    const size_t header = static_cast<unsigned char>(n[8]) | (static_cast<unsigned char>(n[9]) << 8);
    EXPECT_EQ((10 + header) % 64, 0u);
    EXPECT_NE(n.find(m.channels() == 3 ? "'shape': (5, 7, 3)" : "'shape': (5, 7)"), std::string::npos)
        << n.substr(0, 80);
    EXPECT_EQ(n.size(), 10 + header + m.total() * m.channels() * 4);
  }
  // A .npy that is not one is refused by name.
  { std::ofstream(dir / "bad.npy") << "not numpy"; }
  EXPECT_THROW(ReadRaw((dir / "bad.npy").string()), Error);
}

TEST(ImageIo, WriteRefusesUnknownExtensionAndLeavesNothing) {
  const auto dir = testing::TempDir("io");
  cv::Mat img(3, 3, CV_32FC3, cv::Scalar::all(0.25));
  EXPECT_THROW(WriteImage((dir / "out.xyz").string(), img), Error);
  EXPECT_FALSE(std::filesystem::exists(dir / "out.xyz"));
  WriteImage((dir / "out.exr").string(), img);
  EXPECT_NEAR(testing::MaxAbsDiff(ReadColor((dir / "out.exr").string()), img), 0, 1e-7);
  WriteImage((dir / "out.png").string(), img);
  // 8-bit sRGB round trip: half a code value, 0.5/255 in encoded units ~ 0.002 linear here.
  EXPECT_NEAR(testing::MaxAbsDiff(ReadColor((dir / "out.png").string()), img), 0, 0.002);
  int leftovers = 0;
  for (auto& e : std::filesystem::directory_iterator(dir))
    leftovers += e.path().filename().string()[0] == '.';
  EXPECT_EQ(leftovers, 0);
}

// A SIGKILL mid-write leaves a hidden temporary; the next write to that
// folder removes the ones whose process has ended (a child that exited),
// and keeps a running process's (the test's parent) and other hidden files.
TEST(ImageIo, StaleTemporariesOfEndedProcessesAreRemoved) {
  const auto dir = testing::TempDir("stale");
  const pid_t child = ::fork();
  if (child == 0) ::_exit(0);
  ASSERT_GT(child, 0);
  ::waitpid(child, nullptr, 0);
  auto touch = [&](const std::string& name) { std::ofstream(dir / name) << "partial"; };
  const std::string dead = std::to_string(child), alive = std::to_string(::getppid());
  touch(".x.tmp" + dead + "_0.png");
  touch(".x.tmp" + dead + "_12.exr.json");
  std::filesystem::create_directory(dir / (".frames.tmp" + dead + "_3"));
  touch(".frames.tmp" + dead + "_3/frame_00000.png");
  touch(".x.tmp" + alive + "_0.png");
  touch(".hidden.png");
  touch(".x.tmpabc_0.png");
  cv::Mat img(3, 3, CV_32FC3, cv::Scalar::all(0.25));
  WriteImage((dir / "y.png").string(), img);
  std::set<std::string> left;
  for (auto& e : std::filesystem::directory_iterator(dir)) left.insert(e.path().filename().string());
  EXPECT_EQ(left,
            (std::set<std::string>{".x.tmp" + alive + "_0.png", ".hidden.png", ".x.tmpabc_0.png", "y.png"}));
}

TEST(Threads, OneCountForEveryPool) {
  // One setting limits TBB, OpenCV and OpenImageIO alike (a worker of one
  // thread must not encode its files on every core), and 0 gives each
  // library its default back.
  SetThreadCount(0);
  int oiio_default = -1;
  OIIO::getattribute("threads", oiio_default);
  const int cv_default = cv::getNumThreads();
  SetThreadCount(1);
  EXPECT_EQ(tbb::global_control::active_value(tbb::global_control::max_allowed_parallelism), 1u);
  EXPECT_EQ(cv::getNumThreads(), 1);
  int oiio = -1;
  OIIO::getattribute("threads", oiio);
  EXPECT_EQ(oiio, 1);
  SetThreadCount(2);
  EXPECT_EQ(tbb::global_control::active_value(tbb::global_control::max_allowed_parallelism), 2u);
  EXPECT_EQ(cv::getNumThreads(), 2);
  OIIO::getattribute("threads", oiio);
  EXPECT_EQ(oiio, 2);
  SetThreadCount(0);
  OIIO::getattribute("threads", oiio);
  EXPECT_EQ(oiio, oiio_default);
  EXPECT_EQ(cv::getNumThreads(), cv_default);
  EXPECT_THROW(SetThreadCount(-1), Error);
  EXPECT_THROW(SetThreadCount(kMaxThreads + 1), Error);
}

}  // namespace
}  // namespace lgtsim
