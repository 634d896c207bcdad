// A camera simulator for the calibration's nuisance tests
// (tests/capture_nuisance_test.cpp; docs/validation.md, "Shooting your own
// captures"), written apart from the calibration's forward model: it shares
// only the optics formulas of core/spectacle_lens.h (the magnification
// M = 1 / (1 - v P (1 - v / d)) and the chromatic power) and OpenCV.
//
// Path, per photograph (the reference has no lens):
//  1. the chart (validate/chart.h's DrawChart, 2x the frame's resolution,
//     grey reflectance; an occluder, a dark bar on the chart, may be painted
//     on it for one shot);
//  2. for every pixel of a 2x-resolution frame, backwards through the
//     camera: OpenCV radial distortion undone (cv::undistortPoints with the
//     camera's K and (k1, k2)), the trial lens's magnification per channel
//     about its optical centre (possibly decentred; a tilted lens through
//     its oblique powers, core/spectacle_lens.h's TiltedLens), the camera's own motion
//     since the reference (a similarity: scale, rotation, shift about the
//     frame centre), to chart coordinates; cv::remap samples the chart there
//     (a grey wall beyond it), cv::resize INTER_AREA brings it to the frame;
//  3. blur: the geometric defocus pillbox of each channel's effective power
//     F_c M along and across the lens axis (diameter f_px x pupil x |F_c M|),
//     then a small Gaussian for the camera's own optics;
//  4. vignetting (cos^4 falloff 1 / (1 + r^2 / f_v^2)^2 about the frame
//     centre), the lens's transmission per channel, exposure (the chart's
//     white at 80 % of the full well, times the shot's exposure factor:
//     a longer exposure time, a wider aperture, a higher ISO);
//  5. optionally an RGGB Bayer mosaic, shot and read noise on it, 12 bits,
//     OpenCV's demosaic; else noise per channel;
//  6. the camera's white balance (per-channel multipliers on the raw values,
//     which may change between the shots), its tone curve (sRGB, or a pure
//     power law code = l^(1 / tone_gamma)), 8 bits, optionally JPEG
//     (cv::imencode; PhotographJpeg returns the file, which the tests decode
//     with the calibration's reader as `lgtsim calibrate` does); decoded
//     back to "linear" as sRGB, as a user who does not know the camera's
//     curve would. Or (linear_output) the raw values themselves, floating
//     point: a RAW or linear-TIFF capture.
// The chart has a grey step wedge (ChartOptions::step_wedge) from which the
// calibration fits the tone curve.
#pragma once
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <array>
#include <cmath>
#include <numbers>
#include <optional>
#include <vector>

#include "core/image.h"
#include "core/spectacle_lens.h"
#include "validate/chart.h"

namespace lgtsim::nuisance {

inline constexpr int kHi = 2;  // chart and render resolution over the frame's

struct Camera {
  cv::Size frame{900, 630};
  double focal_px = 1000;      // a wide-ish lens: the chart fills the frame
  double pupil_mm = 4.0;       // aperture diameter
  double distance_m = 3.0;     // chart distance
  double k1 = 0, k2 = 0;       // OpenCV radial distortion about the frame centre
  double vignetting_px = 0;    // f_v of the cos^4 falloff; 0: none
  double blur_sigma_px = 0.6;  // the camera's own optics
  double full_well_e = 20000;  // ISO 100 (5000: ISO 400)
  double read_noise_e = 3;
  bool noise = true;
  bool bayer = false;
  int jpeg_quality = 0;        // 0: 8-bit sRGB, no JPEG
  double tone_gamma = 0;       // 0: sRGB; else code = l^(1 / tone_gamma)
  bool linear_output = false;  // step 6 skipped: the white-balanced raw values, float
};

struct Shot {
  std::optional<TrialLens> lens;  // none: the reference
  std::array<double, 3> mu = kLensIndex;
  std::array<double, 3> transmission = {0.925, 0.918, 0.905};
  cv::Point2d optical_centre_offset{0, 0};  // lens decentring from the frame centre, px
  // The camera's motion since the reference: x -> c + s R (x - c) + t.
  double camera_scale = 1, camera_rotation_deg = 0;
  std::array<double, 3> channel_scale{1, 1,
                                      1};  // an extra scale per channel (a test of inconsistent channels)
  cv::Point2d camera_shift{0, 0};
  std::array<double, 3> white_balance{1, 1, 1};  // the camera's channel multipliers for this shot
  double exposure = 1;                           // light collected over the reference's (t / N^2 x ISO)
  double tilt_deg = 0, tilt_axis_deg = 0;        // the trial lens tilted about this meridian
  std::optional<cv::Rect> occluder;              // a dark bar on the chart, frame pixels
  uint64_t seed = 1;
};

// The lens as the camera sees it: tilted (TiltedLens) when the shot says so.
inline std::optional<TrialLens> SeenLens(const Shot& s) {
  if (!s.lens || s.tilt_deg == 0) return s.lens;
  return TiltedLens(*s.lens, s.tilt_deg, s.tilt_axis_deg);
}

inline cv::Point2d FrameCentre(const Camera& cam) {
  return {(cam.frame.width - 1) / 2.0, (cam.frame.height - 1) / 2.0};
}

// The chart drawn at kHi x the frame (its layout in those pixels).
inline lgtsim::Chart HighResolutionChart(const Camera& cam) {
  ChartOptions o;
  o.width = kHi * cam.frame.width, o.height = kHi * cam.frame.height;
  o.distance_m = cam.distance_m;
  o.focal_px = kHi * cam.focal_px;
  o.fiducials_per_row = 11, o.fiducials_per_side = 6;
  o.supersample = 2;
  o.step_wedge = true;
  return DrawChart(o);
}

// The layout in frame pixels (what a user measures on the photograph): the
// high-resolution one halved, white patches shrunk to whole frame pixels.
inline ChartLayout FrameLayout(const ChartLayout& hi, const Camera& cam) {
  ChartLayout l = hi;
  l.width = cam.frame.width, l.height = cam.frame.height;
  l.focal_px = cam.focal_px, l.distance_m = cam.distance_m;
  l.margin_px = hi.margin_px / kHi;
  for (auto& f : l.fiducials) f.x = (f.x - 0.5) / kHi, f.y = (f.y - 0.5) / kHi, f.radius_px /= kHi;
  for (auto& p : l.white_patches) {
    const int x0 = (p.x + kHi - 1) / kHi, y0 = (p.y + kHi - 1) / kHi;
    const int x1 = (p.x + p.w) / kHi, y1 = (p.y + p.h) / kHi;
    p = {x0, y0, x1 - x0, y1 - y0};
  }
  for (auto& t : l.optotypes) t.x = (t.x - 0.5) / kHi, t.y = (t.y - 0.5) / kHi, t.size_px /= kHi;
  for (auto& g : l.grey_steps) {
    const int x0 = (g.x + kHi - 1) / kHi, y0 = (g.y + kHi - 1) / kHi;
    g = {x0, y0, (g.x + g.w) / kHi - x0, (g.y + g.h) / kHi - y0, g.reflectance};
  }
  return l;
}

// Elliptical pillbox of diameters (d_axis, d_across) px, axis phi (display convention), 8x8 sub-samples.
inline cv::Mat Pillbox(double d_axis, double d_across, double axis_deg) {
  const double a = std::max(0.35, d_axis / 2), b = std::max(0.35, d_across / 2);
  const int half = static_cast<int>(std::ceil(std::max(a, b))) + 1;
  cv::Mat k(2 * half + 1, 2 * half + 1, CV_32F, cv::Scalar(0));
  const double phi = axis_deg * std::numbers::pi / 180, ux = std::cos(phi), uy = -std::sin(phi);
  for (int y = -half; y <= half; ++y)
    for (int x = -half; x <= half; ++x) {
      int in = 0;
      for (int sy = 0; sy < 8; ++sy)
        for (int sx = 0; sx < 8; ++sx) {
          const double dx = x + (sx + 0.5) / 8 - 0.5, dy = y + (sy + 0.5) / 8 - 0.5;
          const double along = dx * ux + dy * uy, across = -dx * uy + dy * ux;
          in += along * along / (a * a) + across * across / (b * b) <= 1;
        }
      k.at<float>(y + half, x + half) = static_cast<float>(in);
    }
  return k / cv::sum(k)[0];
}

// Step 2: frame pixels (at kHi x) -> undistorted frame pixels, for every render pixel.
inline cv::Mat UndistortedRenderPoints(const Camera& cam) {
  const cv::Size render(kHi * cam.frame.width, kHi * cam.frame.height);
  cv::Mat pts(render.height * render.width, 1, CV_64FC2);
  for (int y = 0; y < render.height; ++y)
    for (int x = 0; x < render.width; ++x)
      pts.at<cv::Vec2d>(y * render.width + x) = {(x - 0.5) / kHi, (y - 0.5) / kHi};
  if (cam.k1 == 0 && cam.k2 == 0) return pts;
  const cv::Point2d c = FrameCentre(cam);
  const cv::Matx33d k(cam.focal_px, 0, c.x, 0, cam.focal_px, c.y, 0, 0, 1);
  cv::Mat out;
  cv::undistortPoints(pts, out, k, cv::Vec4d(cam.k1, cam.k2, 0, 0), cv::noArray(), k);
  return out;
}

// One channel's chart image at the frame, through lens and camera motion (steps 1-2).
inline cv::Mat Geometry(const cv::Mat& chart, const cv::Mat& undistorted, const Camera& cam, const Shot& s,
                        int ch) {
  const cv::Size render(kHi * cam.frame.width, kHi * cam.frame.height);
  const cv::Point2d c = FrameCentre(cam), o = c + s.optical_centre_offset;
  cv::Matx22d a_inv = cv::Matx22d::eye();
  if (const std::optional<TrialLens> lens = SeenLens(s)) {
    const double k = (s.mu[ch] - 1) / (kLensIndexYellow - 1);
    const double ma = SpectacleMagnification(lens->PowerAlongAxis() * k, lens->vertex_m, cam.distance_m);
    const double mp = SpectacleMagnification(lens->PowerAcrossAxis() * k, lens->vertex_m, cam.distance_m);
    const double phi = lens->axis_deg * std::numbers::pi / 180;
    const cv::Vec2d u(std::cos(phi), -std::sin(phi)), w(std::sin(phi), std::cos(phi));
    a_inv = (u * u.t()) * (1 / ma) + (w * w.t()) * (1 / mp);
  }
  const double th = s.camera_rotation_deg * std::numbers::pi / 180;
  // Inverse similarity: x_ref = c + R^-1 (x1 - c - t) / s, R = [cos sin; -sin cos] (counter-clockwise on
  // screen).
  const cv::Matx22d r_inv(std::cos(th), -std::sin(th), std::sin(th), std::cos(th));
  cv::Mat map_x(render, CV_32F), map_y(render, CV_32F);
  for (int y = 0; y < render.height; ++y)
    for (int x = 0; x < render.width; ++x) {
      const cv::Vec2d xu = undistorted.at<cv::Vec2d>(y * render.width + x);
      const cv::Vec2d x1 = cv::Vec2d(o.x, o.y) + a_inv * (xu - cv::Vec2d(o.x, o.y));
      const cv::Vec2d xr = cv::Vec2d(c.x, c.y) +
                           r_inv *
                               (x1 - cv::Vec2d(c.x, c.y) - cv::Vec2d(s.camera_shift.x, s.camera_shift.y)) *
                               (1 / (s.camera_scale * s.channel_scale[ch]));
      map_x.at<float>(y, x) = static_cast<float>(kHi * xr[0] + 0.5);
      map_y.at<float>(y, x) = static_cast<float>(kHi * xr[1] + 0.5);
    }
  cv::Mat hi, frame;
  cv::remap(chart, hi, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar(0.35));  // grey wall
  cv::resize(hi, frame, cam.frame, 0, 0, cv::INTER_AREA);
  return frame;
}

// Steps 5-6 up to the 8-bit frame (BGR, as OpenCV's encoders take it): noise
// (on a Bayer mosaic or per channel), white balance, tone curve, 8 bits
// (linear_output: the linear RGB floats, before the tone curve).
inline cv::Mat EightBitFrame(const std::vector<cv::Mat>& electrons, const Camera& cam, const Shot& shot) {
  const uint64_t seed = shot.seed;
  cv::RNG rng(seed);
  const cv::Size size = cam.frame;
  auto noisy = [&](double e) {
    const double sd = cam.noise ? std::sqrt(std::max(0.0, e) + cam.read_noise_e * cam.read_noise_e) : 0.0;
    return std::clamp((e + sd * rng.gaussian(1.0)) / cam.full_well_e, 0.0, 1.0);
  };
  cv::Mat linear(size, CV_32FC3);
  if (cam.bayer) {
    cv::Mat mosaic(size, CV_16UC1);
    for (int y = 0; y < size.height; ++y)
      for (int x = 0; x < size.width; ++x) {
        const int ch = (y % 2 == 0) ? (x % 2 == 0 ? 0 : 1) : (x % 2 == 0 ? 1 : 2);  // RGGB
        mosaic.at<uint16_t>(y, x) =
            static_cast<uint16_t>(std::lround(4095 * noisy(electrons[ch].at<float>(y, x))));
      }
    cv::Mat rgb16;
    cv::cvtColor(mosaic, rgb16, cv::COLOR_BayerBG2RGB);  // OpenCV names RGGB by its second row: "BG"
    rgb16.convertTo(linear, CV_32F, 1.0 / 4095);
  } else {
    for (int y = 0; y < size.height; ++y)
      for (int x = 0; x < size.width; ++x)
        for (int ch = 0; ch < 3; ++ch)
          linear.at<cv::Vec3f>(y, x)[ch] = static_cast<float>(noisy(electrons[ch].at<float>(y, x)));
  }
  cv::Mat balanced =
              linear.mul(cv::Scalar(shot.white_balance[0], shot.white_balance[1], shot.white_balance[2])),
          rgb_code;
  cv::min(cv::max(balanced, 0.0), 1.0, balanced);
  if (cam.linear_output) return balanced;  // CV_32FC3 RGB, linear
  if (cam.tone_gamma > 0) {
    cv::Mat code;
    cv::pow(balanced, 1 / cam.tone_gamma, code);
    code.convertTo(rgb_code, CV_8UC3, 255.0);  // rounded
  } else {
    rgb_code = EncodeEightBit(balanced);
  }
  cv::Mat bgr8;
  cv::cvtColor(rgb_code, bgr8, cv::COLOR_RGB2BGR);
  return bgr8;
}

// The camera's JPEG file (OpenCV's encoder, libjpeg's 4:2:0 at jpeg_quality).
inline std::vector<uint8_t> JpegFile(const cv::Mat& bgr8, int quality) {
  std::vector<uint8_t> buf;
  cv::imencode(".jpg", bgr8, buf, {cv::IMWRITE_JPEG_QUALITY, quality});
  return buf;
}

// Steps 5-6 and back to "linear" as sRGB: 8 bits, JPEG (decoded by OpenCV's
// libjpeg to rounded RGB) when jpeg_quality > 0.
inline cv::Mat Record(const std::vector<cv::Mat>& electrons, const Camera& cam, const Shot& shot) {
  cv::Mat bgr8 = EightBitFrame(electrons, cam, shot);
  if (cam.linear_output) return bgr8;  // already linear RGB float
  if (cam.jpeg_quality > 0) bgr8 = cv::imdecode(JpegFile(bgr8, cam.jpeg_quality), cv::IMREAD_COLOR);
  cv::Mat rgb8;
  cv::cvtColor(bgr8, rgb8, cv::COLOR_BGR2RGB);
  return DecodeEightBit(rgb8);
}

// Steps 1-4: the electrons of each channel (R, G, B) of one photograph.
inline std::vector<cv::Mat> Exposure(const lgtsim::Chart& hi_chart, const Camera& cam, const Shot& s) {
  cv::Mat chart;
  cv::extractChannel(hi_chart.image, chart, 1);
  if (s.occluder) {
    const cv::Rect r(s.occluder->x * kHi, s.occluder->y * kHi, s.occluder->width * kHi,
                     s.occluder->height * kHi);
    chart = chart.clone();
    chart(r & cv::Rect(0, 0, chart.cols, chart.rows)).setTo(0.08);
  }
  const cv::Mat undistorted = UndistortedRenderPoints(cam);
  const cv::Point2d c = FrameCentre(cam);
  cv::Mat vignetting(cam.frame, CV_32F, cv::Scalar(1));
  if (cam.vignetting_px > 0)
    for (int y = 0; y < cam.frame.height; ++y)
      for (int x = 0; x < cam.frame.width; ++x) {
        const double q =
            1 + (std::pow(x - c.x, 2) + std::pow(y - c.y, 2)) / (cam.vignetting_px * cam.vignetting_px);
        vignetting.at<float>(y, x) = static_cast<float>(1 / (q * q));
      }
  std::vector<cv::Mat> electrons(3);
  for (int ch = 0; ch < 3; ++ch) {
    cv::Mat img = Geometry(chart, undistorted, cam, s, ch);
    if (const std::optional<TrialLens> lens = SeenLens(s)) {
      const double k = (s.mu[ch] - 1) / (kLensIndexYellow - 1);
      const double fa = EffectivePower(lens->PowerAlongAxis(), lens->vertex_m) * k;
      const double fp = EffectivePower(lens->PowerAcrossAxis(), lens->vertex_m) * k;
      const double px_per_d = cam.focal_px * cam.pupil_mm * 1e-3;
      cv::filter2D(img, img, -1, Pillbox(px_per_d * std::abs(fa), px_per_d * std::abs(fp), lens->axis_deg),
                   {-1, -1}, 0, cv::BORDER_REPLICATE);
    }
    cv::GaussianBlur(img, img, {0, 0}, cam.blur_sigma_px);
    const double t = s.lens ? s.transmission[ch] : 1.0;
    electrons[ch] = img.mul(vignetting) * (0.8 * cam.full_well_e * t * s.exposure);
  }
  return electrons;
}

// One photograph, CV_32FC3 linear RGB (through 8 bits).
inline cv::Mat Photograph(const lgtsim::Chart& hi_chart, const Camera& cam, const Shot& s) {
  return Record(Exposure(hi_chart, cam, s), cam, s);
}

// One photograph as the camera's JPEG file (jpeg_quality > 0).
inline std::vector<uint8_t> PhotographJpeg(const lgtsim::Chart& hi_chart, const Camera& cam, const Shot& s) {
  return JpegFile(EightBitFrame(Exposure(hi_chart, cam, s), cam, s), cam.jpeg_quality);
}

// The camera as OpenCV's cv::FileStorage writes cv::calibrateCamera's result.
inline void WriteOpenCvCamera(const std::string& path, const Camera& cam) {
  const cv::Point2d c = FrameCentre(cam);
  cv::FileStorage fs(path, cv::FileStorage::WRITE);
  fs << "image_width" << cam.frame.width << "image_height" << cam.frame.height;
  fs << "camera_matrix" << cv::Mat(cv::Matx33d(cam.focal_px, 0, c.x, 0, cam.focal_px, c.y, 0, 0, 1));
  fs << "distortion_coefficients" << cv::Mat(cv::Matx<double, 1, 5>(cam.k1, cam.k2, 0, 0, 0));
}

}  // namespace lgtsim::nuisance
