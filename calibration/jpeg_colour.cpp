#include "calibration/jpeg_colour.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <cmath>
#include <cstdlib>
#include <vector>

#include "core/error.h"
#include "core/image.h"

namespace lgtsim::calibration {

namespace {

// libjpeg's ycc_rgb_convert tables: FIX(x) = x * 2^16 rounded, ONE_HALF = 2^15.
constexpr int kCrR = 91881, kCbB = 116130, kCbG = -22554, kCrG = -46802, kHalf = 1 << 15;
int DecodedR(int y, int cr) { return y + ((kCrR * cr + kHalf) >> 16); }
int DecodedB(int y, int cb) { return y + ((kCbB * cb + kHalf) >> 16); }
int DecodedG(int y, int cb, int cr) { return y + ((kCbG * cb + kCrG * cr + kHalf) >> 16); }

// The exact inverse (code values) of the integer triple that decodes to (r, g, b), if any.
bool Undo(int r, int g, int b, cv::Vec3f& out) {
  if (r <= 0 || g <= 0 || b <= 0 || r >= 255 || g >= 255 || b >= 255) return false;  // clipped: not invertible
  const int y0 = static_cast<int>(std::lround(0.299 * r + 0.587 * g + 0.114 * b));
  int best = 3;
  for (int dy = -2; dy <= 2; ++dy) {
    if (std::abs(dy) >= best) continue;
    const int y = y0 + dy;
    if (y < 0 || y > 255) continue;
    const int cr0 = static_cast<int>(std::floor((r - y) / 1.402)), cb0 = static_cast<int>(std::floor((b - y) / 1.772));
    for (int cr = cr0 - 1; cr <= cr0 + 2; ++cr) {
      if (DecodedR(y, cr) != r) continue;
      for (int cb = cb0 - 1; cb <= cb0 + 2; ++cb) {
        if (DecodedB(y, cb) != b || DecodedG(y, cb, cr) != g) continue;
        best = std::abs(dy);
        out = cv::Vec3f(static_cast<float>(y + 1.402 * cr), static_cast<float>(y - 0.34414 * cb - 0.71414 * cr),
                        static_cast<float>(y + 1.772 * cb));
      }
    }
  }
  return best < 3;
}

}  // namespace

JpegColourResult UndoJpegColourRounding(const cv::Mat& linear) {
  Require(!linear.empty() && linear.type() == CV_32FC3, "JPEG colour: needs a linear RGB float image");
  cv::Mat code = LinearToSrgb(linear) * 255.0;
  CV_Assert(code.isContinuous());
  const float* v = code.ptr<float>();
  for (size_t i = 0; i < code.total() * 3; ++i)
    if (std::abs(v[i] - std::round(v[i])) > 0.02f) return {linear.clone(), 0.0};  // not from 8-bit data
  std::vector<int> undone_in_row(code.rows, 0);
  tbb::parallel_for(tbb::blocked_range<int>(0, code.rows), [&](const tbb::blocked_range<int>& rows) {
    for (int y = rows.begin(); y < rows.end(); ++y) {
      cv::Vec3f* row = code.ptr<cv::Vec3f>(y);
      for (int x = 0; x < code.cols; ++x) {
        cv::Vec3f exact;
        const cv::Vec3f& c = row[x];
        if (Undo(static_cast<int>(std::lround(c[0])), static_cast<int>(std::lround(c[1])),
                 static_cast<int>(std::lround(c[2])), exact)) {
          row[x] = exact;
          ++undone_in_row[y];
        }
      }
    }
  });
  size_t undone = 0;
  for (int n : undone_in_row) undone += n;
  return {SrgbToLinear(code / 255.0), static_cast<double>(undone) / code.total()};
}

}  // namespace lgtsim::calibration
