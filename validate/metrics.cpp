#include "validate/metrics.h"

#include <cmath>
#include <cstdio>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "core/error.h"
#include "core/image.h"
#include "core/text_io.h"

namespace lgtsim {
namespace {

// scipy.ndimage's 1-D Gaussian: exp(-x^2 / (2 sigma^2)) for x = -5..5, normalised.
cv::Mat SsimKernel() {
  cv::Mat k(kSsimWindow, 1, CV_64F);
  double sum = 0;
  for (int i = 0; i < kSsimWindow; ++i) {
    const double x = i - kSsimBorder;
    k.at<double>(i) = std::exp(-0.5 * x * x / (kSsimSigma * kSsimSigma));
    sum += k.at<double>(i);
  }
  return k / sum;
}

cv::Mat Smooth(const cv::Mat& m, const cv::Mat& k) {
  cv::Mat out;
  cv::sepFilter2D(m, out, CV_64F, k, k, cv::Point(-1, -1), 0, cv::BORDER_REFLECT);
  return out;
}

// One channel's SSIM map (scikit-image's steps, population covariance).
cv::Mat SsimMap(const cv::Mat& x, const cv::Mat& y, const cv::Mat& k) {
  const double c1 = std::pow(kSsimK1 * kSsimRange, 2), c2 = std::pow(kSsimK2 * kSsimRange, 2);
  const cv::Mat ux = Smooth(x, k), uy = Smooth(y, k);
  const cv::Mat uxx = Smooth(x.mul(x), k), uyy = Smooth(y.mul(y), k), uxy = Smooth(x.mul(y), k);
  const cv::Mat vx = uxx - ux.mul(ux), vy = uyy - uy.mul(uy), vxy = uxy - ux.mul(uy);
  const cv::Mat a1 = 2 * ux.mul(uy) + c1, a2 = 2 * vxy + c2;
  const cv::Mat b1 = ux.mul(ux) + uy.mul(uy) + c1, b2 = vx + vy + c2;
  cv::Mat s;
  cv::divide(a1.mul(a2), b1.mul(b2), s);
  return s;
}

double Psnr(double mse) {
  return mse == 0 ? std::numeric_limits<double>::infinity() : 10 * std::log10(kSsimRange * kSsimRange / mse);
}

}  // namespace

ImageComparison Compare(const cv::Mat& a_full, const cv::Mat& b_full, const CompareOptions& options) {
  Require(!a_full.empty() && !b_full.empty(), "cannot compare an empty image");
  Require(a_full.size() == b_full.size(),
          "cannot compare images of different sizes: " + std::to_string(a_full.cols) + "x" +
              std::to_string(a_full.rows) + " and " + std::to_string(b_full.cols) + "x" +
              std::to_string(b_full.rows));
  Require(a_full.type() == b_full.type() && a_full.depth() == CV_8U &&
              (a_full.channels() == 3 || a_full.channels() == 1),
          "the metrics compare 8-bit images with 1 or 3 channels of the same type");
  cv::Rect roi = options.roi.empty() ? cv::Rect(0, 0, a_full.cols, a_full.rows) : options.roi;
  Require(roi.x >= 0 && roi.y >= 0 && roi.x + roi.width <= a_full.cols && roi.y + roi.height <= a_full.rows,
          "region of interest " + std::to_string(roi.x) + "," + std::to_string(roi.y) + "," +
              std::to_string(roi.width) + "," + std::to_string(roi.height) + " lies outside the " +
              std::to_string(a_full.cols) + "x" + std::to_string(a_full.rows) + " image");
  // scikit-image refuses images smaller than the window; the border crop needs more than 2 * 5.
  Require(
      roi.width >= kSsimWindow && roi.height >= kSsimWindow,
      "SSIM needs at least " + std::to_string(kSsimWindow) + "x" + std::to_string(kSsimWindow) + " pixels");

  std::vector<cv::Mat> a_ch, b_ch;
  cv::split(a_full(roi), a_ch);
  cv::split(b_full(roi), b_ch);
  const cv::Mat kernel = SsimKernel();
  const cv::Rect inner(kSsimBorder, kSsimBorder, roi.width - 2 * kSsimBorder, roi.height - 2 * kSsimBorder);

  ImageComparison r;
  std::vector<cv::Mat> maps;
  double mse_sum = 0, ssim_sum = 0;
  const int n = static_cast<int>(a_ch.size());
  for (int c = 0; c < n; ++c) {
    cv::Mat x, y;
    a_ch[c].convertTo(x, CV_64F);
    b_ch[c].convertTo(y, CV_64F);
    const cv::Mat s = SsimMap(x, y, kernel);
    const double ssim = cv::mean(s(inner))[0];
    const cv::Mat d = x - y;
    const double mse = cv::mean(d.mul(d))[0];
    ssim_sum += ssim;
    mse_sum += mse;
    if (c < 3) {
      r.ssim_per_channel[c] = ssim;
      r.psnr_per_channel[c] = Psnr(mse);
    }
    if (options.want_map) maps.push_back(s);
  }
  if (n == 1) {  // grey: every channel the same
    r.ssim_per_channel.fill(r.ssim_per_channel[0]);
    r.psnr_per_channel.fill(r.psnr_per_channel[0]);
  }
  r.ssim = ssim_sum / n;
  r.mse = mse_sum / n;
  r.psnr = Psnr(r.mse);
  if (options.want_map) {
    if (n == 1) maps = {maps[0], maps[0], maps[0]};
    cv::merge(maps, r.ssim_map);
  }
  return r;
}

std::string FormatDecibels(double psnr, int digits) {
  if (std::isinf(psnr)) return psnr > 0 ? "inf" : "-inf";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", digits, psnr);
  return buf;
}

nlohmann::json ComparisonJson(const ImageComparison& r) {
  nlohmann::json j;
  j["ssim"] = r.ssim;
  j["psnr"] = JsonNumber(r.psnr);
  j["mse"] = r.mse;
  j["ssim_per_channel"] = {r.ssim_per_channel[0], r.ssim_per_channel[1], r.ssim_per_channel[2]};
  j["psnr_per_channel"] = {JsonNumber(r.psnr_per_channel[0]), JsonNumber(r.psnr_per_channel[1]),
                           JsonNumber(r.psnr_per_channel[2])};
  return j;
}

}  // namespace lgtsim
