#include "lgt/diffraction.h"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <vector>

#include "core/error.h"

namespace lgtsim {

double AiryFirstZeroPx(double pupil_mm, double wavelength_nm, double focal_px) {
  return 1.22 * wavelength_nm * 1e-9 / (pupil_mm * 1e-3) * focal_px;
}

namespace {
// (2 J1(v) / v)^2, 1 at v = 0.
double AiryIntensity(double v) {
  if (v < 1e-8) return 1.0;
  const double a = 2 * std::cyl_bessel_j(1.0, v) / v;
  return a * a;
}
}  // namespace

cv::Mat AiryPattern(double pupil_mm, double wavelength_nm, double focal_px) {
  Require(std::isfinite(pupil_mm) && pupil_mm > 0 && std::isfinite(wavelength_nm) && wavelength_nm > 0 &&
              std::isfinite(focal_px) && focal_px > 0,
          "diffraction needs a pupil, a wavelength and a focal length > 0");
  const double zero_px = AiryFirstZeroPx(pupil_mm, wavelength_nm, focal_px);
  const int R = std::max(2, static_cast<int>(std::ceil(16 * zero_px)));
  Require(R <= 1024, "diffraction: the Airy pattern would reach " + std::to_string(R) + " px (first zero " +
                         std::to_string(zero_px) + " px); lower the focal length");
  // Samples per pixel side: 9, or enough that the central lobe gets ~18 across.
  int sub = std::max(9, static_cast<int>(std::ceil(18 / (2 * zero_px))));
  if (sub % 2 == 0) ++sub;
  const double v_per_px = std::numbers::pi * pupil_mm * 1e-3 / (wavelength_nm * 1e-9) / focal_px;
  // The radial profile tabulated at 1/4000 of the first zero, read linearly
  // (error ~1e-7 of the peak; J1 is costly and the kernel has up to 1e7 samples).
  const double dr = zero_px / 4000;
  std::vector<double> table(static_cast<size_t>(std::ceil((R + 1) * std::sqrt(2.0) / dr)) + 2);
  for (size_t i = 0; i < table.size(); ++i) table[i] = AiryIntensity(v_per_px * dr * double(i));
  auto profile = [&](double r_px) {
    const double t = r_px / dr;
    const size_t i = static_cast<size_t>(t);
    return table[i] + (t - double(i)) * (table[i + 1] - table[i]);
  };
  cv::Mat k(2 * R + 1, 2 * R + 1, CV_64FC1);
  for (int r = -R; r <= R; ++r)
    for (int c = -R; c <= R; ++c) {
      double s = 0;
      for (int i = 0; i < sub; ++i)
        for (int j = 0; j < sub; ++j) {
          const double x = c + (i + 0.5) / sub - 0.5, y = r + (j + 0.5) / sub - 0.5;
          s += profile(std::hypot(x, y));
        }
      k.at<double>(r + R, c + R) = s;
    }
  k /= cv::sum(k)[0];
  cv::Mat out;
  k.convertTo(out, CV_32F);
  return out;
}

cv::Mat WithDiffraction(const cv::Mat& image, double pupil_mm, double focal_px,
                        const std::array<double, 3>& wavelengths_nm, int border) {
  Require(image.depth() == CV_32F && (image.channels() == 1 || image.channels() == 3),
          "diffraction: expected a float image of 1 or 3 channels");
  std::vector<cv::Mat> ch;
  cv::split(image, ch);
  for (size_t c = 0; c < ch.size(); ++c)
    cv::filter2D(ch[c], ch[c], CV_32F, AiryPattern(pupil_mm, wavelengths_nm[c], focal_px), cv::Point(-1, -1),
                 0, border);
  // Large kernels go through the DFT, whose rounding leaves ~1e-9 of either
  // sign where the image is black; light is not negative.
  for (cv::Mat& c : ch) cv::max(c, 0.0, c);
  cv::Mat out;
  cv::merge(ch, out);
  return out;
}

cv::Mat PointSpreadWithDiffraction(const cv::Mat& psf, double pupil_mm, double focal_px,
                                   const std::array<double, 3>& wavelengths_nm, int side) {
  int reach = 0;
  for (int c = 0; c < psf.channels(); ++c)
    reach = std::max(reach, AiryPattern(pupil_mm, wavelengths_nm[c], focal_px).rows / 2);
  cv::Mat padded;
  cv::copyMakeBorder(psf, padded, reach, reach, reach, reach, cv::BORDER_CONSTANT, cv::Scalar::all(0));
  cv::Mat out = WithDiffraction(padded, pupil_mm, focal_px, wavelengths_nm, cv::BORDER_CONSTANT);
  if (side <= 0) return out;
  Require(side % 2 == 1 && side <= out.rows,
          "diffraction: the PSF side must be odd and fit the padded image");
  const int o = (out.rows - side) / 2;
  return out(cv::Rect(o, o, side, side)).clone();
}

int AiryOversampling(double pupil_mm, double shortest_wavelength_nm, double focal_px, double blur_px,
                     int side) {
  const double zero = AiryFirstZeroPx(pupil_mm, shortest_wavelength_nm, focal_px);
  int s = zero >= 2 || !(blur_px < 8) ? 1 : static_cast<int>(std::ceil(2 / zero));
  s = std::min(s, std::max(1, 1023 / std::max(1, side)));
  return s % 2 == 1 ? s : s - 1;
}

cv::Mat PointSpreadWithDiffraction(const GeometricPointSpread& geometric, double blur_px, double pupil_mm,
                                   double focal_px, const std::array<double, 3>& wavelengths_nm, int side) {
  const cv::Mat coarse = side > 0 ? cv::Mat() : geometric(focal_px, 0);
  const int n = side > 0 ? side : coarse.rows;
  int reach = 0;  // the widest channel's Airy radius in pixels of focal_px
  for (const double nm : wavelengths_nm)
    reach = std::max(reach, AiryPattern(pupil_mm, nm, focal_px).rows / 2);
  const double shortest = *std::min_element(wavelengths_nm.begin(), wavelengths_nm.end());
  const int s = AiryOversampling(pupil_mm, shortest, focal_px, blur_px, n + 2 * reach);
  if (s == 1)
    return PointSpreadWithDiffraction(side > 0 ? geometric(focal_px, n) : coarse, pupil_mm, focal_px,
                                      wavelengths_nm, side);
  // The fine Airy radius, ceil(16 s zero), is at most s * reach: a padding of
  // s * reach fine px holds it, and the padded side stays a multiple of s.
  const cv::Mat fine = geometric(focal_px * s, n * s);
  Require(fine.rows == n * s && fine.cols == n * s, "diffraction: the fine point spread has the wrong side");
  cv::Mat padded;
  cv::copyMakeBorder(fine, padded, s * reach, s * reach, s * reach, s * reach, cv::BORDER_CONSTANT,
                     cv::Scalar::all(0));
  const cv::Mat spread = WithDiffraction(padded, pupil_mm, focal_px * s, wavelengths_nm, cv::BORDER_CONSTANT);
  // INTER_AREA at a whole factor is the mean of each s x s block; times s^2, their sum.
  cv::Mat out;
  cv::resize(spread, out, cv::Size(n + 2 * reach, n + 2 * reach), 0, 0, cv::INTER_AREA);
  out *= double(s) * s;
  if (side <= 0) return out;
  const int o = (out.rows - side) / 2;
  return out(cv::Rect(o, o, side, side)).clone();
}

}  // namespace lgtsim
