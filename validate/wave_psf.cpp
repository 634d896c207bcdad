#include "validate/wave_psf.h"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "core/error.h"
#include "core/zernike.h"

namespace lgtsim {

namespace {
double AiryRadiusPx(const WavePsfSpec& s) {
  return 1.22 * s.wavelength_nm * 1e-9 / (s.pupil_mm * 1e-3) * s.focal_px;
}
}  // namespace

int WavePsfSize(const WavePsfSpec& s) {
  const double blur =
      s.focal_px * s.pupil_mm * 1e-3 * std::max(std::abs(s.defocus_axis_D), std::abs(s.defocus_across_D));
  const double hoa = s.higher_order ? s.focal_px * s.higher_order->MaxSlope() : 0.0;
  const int half = static_cast<int>(std::ceil(blur / 2 + hoa + std::max(4.0, 4 * AiryRadiusPx(s)))) + 1;
  return 2 * half + 1;
}

cv::Mat WavePointSpread(const WavePsfSpec& s) {
  Require(std::isfinite(s.pupil_mm) && s.pupil_mm > 0, "wave PSF: pupil must be > 0 mm");
  Require(std::isfinite(s.wavelength_nm) && s.wavelength_nm > 0, "wave PSF: wavelength must be > 0 nm");
  Require(std::isfinite(s.focal_px) && s.focal_px > 0, "wave PSF: focal length must be > 0 px");
  Require(std::isfinite(s.defocus_axis_D) && std::isfinite(s.defocus_across_D) && std::isfinite(s.axis_deg),
          "wave PSF: defocus and axis must be finite");
  Require(!s.higher_order || s.higher_order->pupil_mm() >= s.pupil_mm * (1 - 1e-12),
          "wave PSF: the higher orders must be stated over a pupil no smaller than the PSF's");
  const int size = s.size > 0 ? s.size : WavePsfSize(s);
  Require(size % 2 == 1 && size <= 4095, "wave PSF: the side must be odd and at most 4095 px");
  const double lambda = s.wavelength_nm * 1e-9, A = s.pupil_mm * 1e-3;

  // 1. Fine samples per pixel: the pupil window k lambda f_px must hold 2 A.
  int k = s.oversample;
  if (k <= 0) {
    k = static_cast<int>(std::ceil(2 * A / (lambda * s.focal_px)));
    if (k % 2 == 0) ++k;
  }
  Require(k % 2 == 1, "wave PSF: oversampling must be odd");
  const double window_m = k * lambda * s.focal_px;  // N dx
  // 2. FFT size: the field holds twice the output window, the pupil >= 128 samples.
  const int fine = k * size;
  int n = std::max(2 * fine, static_cast<int>(std::ceil(128 * window_m / A)));
  n = cv::getOptimalDFTSize(n + (n % 2));
  if (n % 2) n = cv::getOptimalDFTSize(n + 1);
  Require(n <= 16384, "wave PSF: the FFT would be too large (" + std::to_string(n) + ")");
  const double dx = window_m / n;

  // 3. Pupil function P exp(i 2 pi W / lambda), centred at sample n/2, y up = -row.
  const double phi = s.axis_deg * std::numbers::pi / 180, c = std::cos(phi), sn = std::sin(phi);
  const double r2max = A * A / 4;
  cv::Mat field = cv::Mat::zeros(n, n, CV_64FC2);
  const int reach = static_cast<int>(std::ceil(A / 2 / dx)) + 1;
  constexpr int kSub = 4;  // edge coverage samples per axis
  for (int m = n / 2 - reach; m <= n / 2 + reach; ++m) {
    auto* row = field.ptr<cv::Vec2d>(m);
    for (int q = n / 2 - reach; q <= n / 2 + reach; ++q) {
      const double x = (q - n / 2) * dx, y = -(m - n / 2) * dx;
      const double r_in = std::hypot(std::abs(x) - dx / 2 > 0 ? std::abs(x) - dx / 2 : 0,
                                     std::abs(y) - dx / 2 > 0 ? std::abs(y) - dx / 2 : 0);
      const double r_out = std::hypot(std::abs(x) + dx / 2, std::abs(y) + dx / 2);
      double cover;
      if (r_out * r_out <= r2max)
        cover = 1;
      else if (r_in * r_in > r2max)
        continue;
      else {
        int inside = 0;
        for (int a = 0; a < kSub; ++a)
          for (int b = 0; b < kSub; ++b) {
            const double xs = x + ((a + 0.5) / kSub - 0.5) * dx, ys = y + ((b + 0.5) / kSub - 0.5) * dx;
            inside += xs * xs + ys * ys <= r2max;
          }
        if (inside == 0) continue;
        cover = static_cast<double>(inside) / (kSub * kSub);
      }
      const double xa = c * x + sn * y, ya = -sn * x + c * y;  // axis frame
      double w = -(s.defocus_axis_D * xa * xa + s.defocus_across_D * ya * ya) / 2;
      if (s.higher_order) w -= s.higher_order->WavefrontM(x, y);
      const double phase = -2 * std::numbers::pi * w / lambda;  // conjugate: the renderer's orientation
      row[q] = cv::Vec2d(cover * std::cos(phase), cover * std::sin(phase));
    }
  }
  // 4. |FFT|^2: index u <-> angle u lambda / (n dx) = u / (k f_px), the gradient of W.
  cv::dft(field, field, cv::DFT_COMPLEX_OUTPUT);
  // 5. The central k * size fine samples, zero angle at the centre pixel's centre sample.
  cv::Mat psf = cv::Mat::zeros(size, size, CV_64FC1);
  const int half_fine = (fine - 1) / 2;
  for (int v = -half_fine; v <= half_fine; ++v) {
    const auto* row = field.ptr<cv::Vec2d>((v + n) % n);
    const int pr = (v + half_fine) / k, sub_r = (v + half_fine) % k;
    for (int u = -half_fine; u <= half_fine; ++u) {
      const int pc = (u + half_fine) / k, sub_c = (u + half_fine) % k;
      if (!s.integrate_pixel && (sub_r != k / 2 || sub_c != k / 2)) continue;
      const cv::Vec2d z = row[(u + n) % n];
      psf.at<double>(pr, pc) += z[0] * z[0] + z[1] * z[1];
    }
  }
  const double total = cv::sum(psf)[0];
  Require(total > 0, "wave PSF: no energy in the window");
  return psf / total;
}

SpreadMoments MeasureMoments(const cv::Mat& psf) {
  cv::Mat p;
  psf.convertTo(p, CV_64F);
  double sum = 0, mx = 0, my = 0;
  for (int r = 0; r < p.rows; ++r)
    for (int c = 0; c < p.cols; ++c) {
      const double w = p.at<double>(r, c);
      sum += w;
      mx += w * c;
      my += w * r;
    }
  Require(sum > 0, "moments of an empty PSF");
  SpreadMoments m;
  m.mean_x = mx / sum;
  m.mean_y = my / sum;
  for (int r = 0; r < p.rows; ++r)
    for (int c = 0; c < p.cols; ++c) {
      const double w = p.at<double>(r, c) / sum, x = c - m.mean_x, y = r - m.mean_y;
      m.xx += w * x * x;
      m.yy += w * y * y;
      m.xy += w * x * y;
    }
  return m;
}

}  // namespace lgtsim
