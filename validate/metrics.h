// Image-quality metrics for comparing a simulation with a capture
// (optics-model.md, "Metrics"): SSIM as in Wang et al. 2004 and PSNR, both on
// 8-bit sRGB-encoded images, the values a camera JPEG holds.
//
// SSIM: each channel is filtered with a separable Gaussian window of 11 taps,
// sigma 1.5 (scikit-image's truncate 3.5: radius int(3.5 * 1.5 + 0.5) = 5),
// borders reflected (d c b a | a b c d, scipy.ndimage's 'reflect'), population
// (co)variances, K1 = 0.01, K2 = 0.03, L = 255; the SSIM map's 5-pixel border
// is left out of each channel's mean, and colour SSIM is the mean of the
// per-channel means. This is scikit-image's
//   structural_similarity(a, b, gaussian_weights=True, sigma=1.5,
//       use_sample_covariance=False, data_range=255, channel_axis=-1)
// step for step, in double precision.
// PSNR: 10 log10(255^2 / MSE), MSE pooled over every pixel and channel
// (scikit-image's peak_signal_noise_ratio(a, b, data_range=255)); identical
// images give +infinity. A region of interest crops both images first, so
// the result equals the same functions run on the cropped arrays.
//
// Compare returns one ImageComparison that the CLI, the tests, table2 and the
// reports all print. Errors (size or type mismatch, an ROI outside the image,
// an image smaller than the window) throw lgtsim::Error.
#pragma once
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include <array>
#include <limits>
#include <string>

#include "core/image.h"  // EncodeEightBit / DecodeEightBit / ReadEightBit: the 8-bit images compared

namespace lgtsim {

struct ImageComparison {
  double ssim = 0;                           // mean of the per-channel SSIM means
  double psnr = 0;                           // dB, pooled MSE; +inf when identical
  double mse = 0;                            // pooled, in 8-bit units squared
  std::array<double, 3> ssim_per_channel{};  // R, G, B
  std::array<double, 3> psnr_per_channel{};  // R, G, B; +inf for an identical channel
  cv::Mat ssim_map;                          // CV_64FC3 local SSIM (ROI size), when asked for
};

struct CompareOptions {
  cv::Rect roi;           // empty = the whole image
  bool want_map = false;  // fill ImageComparison::ssim_map
};

// The fixed SSIM parameters (Wang et al. 2004 as the model page fixes them).
inline constexpr int kSsimWindow = 11;     // taps, = 2 * int(3.5 * 1.5 + 0.5) + 1
inline constexpr double kSsimSigma = 1.5;  // Gaussian window sigma, pixels
inline constexpr double kSsimK1 = 0.01, kSsimK2 = 0.03, kSsimRange = 255.0;
inline constexpr int kSsimBorder = (kSsimWindow - 1) / 2;  // 5 pixels left out

// Compares two CV_8UC3 (or CV_8UC1) images of the same size. `a` is the
// reference ("image_true"), `b` the test image; both metrics are symmetric.
ImageComparison Compare(const cv::Mat& a, const cv::Mat& b, const CompareOptions& options = {});

// {"ssim", "psnr", "mse", "ssim_per_channel": [r, g, b], "psnr_per_channel": [r, g, b]},
// an infinite PSNR as "inf" (core/text_io.h JsonNumber): the one JSON form
// that `compare --json`, `capture` and `table2` share.
nlohmann::json ComparisonJson(const ImageComparison& r);

// "inf" for +infinity, else the value with `digits` decimals.
std::string FormatDecibels(double psnr, int digits = 3);

}  // namespace lgtsim
