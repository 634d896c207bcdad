#include "calibration/jpeg_colour.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <csetjmp>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <vector>

#include <jpeglib.h>

#include "core/error.h"
#include "core/image.h"

namespace lgtsim::calibration {

namespace {

// libjpeg's ycc_rgb_convert tables: FIX(x) = x * 2^16 rounded, ONE_HALF = 2^15.
constexpr int kCrR = 91881, kCbB = 116130, kCbG = -22554, kCrG = -46802, kHalf = 1 << 15;
// The JFIF standard's exact coefficients (the tables above are these x 2^16, rounded).
constexpr double kJfifCrR = 1.402, kJfifCbG = 0.344136, kJfifCrG = 0.714136, kJfifCbB = 1.772;
int DecodedR(int y, int cr) { return y + ((kCrR * cr + kHalf) >> 16); }
int DecodedB(int y, int cb) { return y + ((kCbB * cb + kHalf) >> 16); }
int DecodedG(int y, int cb, int cr) { return y + ((kCbG * cb + kCrG * cr + kHalf) >> 16); }

// The exact inverse (code values) of the integer triple that decodes to (r, g, b), if any.
bool Undo(int r, int g, int b, cv::Vec3f& out) {
  if (r <= 0 || g <= 0 || b <= 0 || r >= 255 || g >= 255 || b >= 255)
    return false;  // clipped: not invertible
  const int y0 = static_cast<int>(std::lround(0.299 * r + 0.587 * g + 0.114 * b));
  int best = 3;
  for (int dy = -2; dy <= 2; ++dy) {
    if (std::abs(dy) >= best) continue;
    const int y = y0 + dy;
    if (y < 0 || y > 255) continue;
    const int cr0 = static_cast<int>(std::floor((r - y) / 1.402)),
              cb0 = static_cast<int>(std::floor((b - y) / 1.772));
    for (int cr = cr0 - 1; cr <= cr0 + 2; ++cr) {
      if (DecodedR(y, cr) != r) continue;
      for (int cb = cb0 - 1; cb <= cb0 + 2; ++cb) {
        if (DecodedB(y, cb) != b || DecodedG(y, cb, cr) != g) continue;
        best = std::abs(dy);
        out = cv::Vec3f(static_cast<float>(y + kJfifCrR * cr),
                        static_cast<float>(y - kJfifCbG * cb - kJfifCrG * cr),
                        static_cast<float>(y + kJfifCbB * cb));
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

namespace {

// libjpeg's errors come back through longjmp (the library is C: no exception
// may cross it); the message is kept for the lgtsim::Error.
struct JpegErrorManager {
  jpeg_error_mgr pub;
  std::jmp_buf jump;
  char message[JMSG_LENGTH_MAX] = "";
};

void JpegErrorExit(j_common_ptr cinfo) {
  auto* err = reinterpret_cast<JpegErrorManager*>(cinfo->err);
  (*cinfo->err->format_message)(cinfo, err->message);
  std::longjmp(err->jump, 1);
}

// A corrupt-data warning (a truncated file, a bad Huffman code) is an error here.
void JpegWarning(j_common_ptr cinfo, int level) {
  if (level < 0) JpegErrorExit(cinfo);
}

// Decodes into `ycc` (CV_8UC3 Y, Cb, Cr, or CV_8UC1 grey); false with `err.message` on failure.
bool DecodeYcc(std::FILE* file, JpegErrorManager& err, cv::Mat& ycc) {
  jpeg_decompress_struct cinfo;
  cinfo.err = jpeg_std_error(&err.pub);
  err.pub.error_exit = JpegErrorExit;
  err.pub.emit_message = JpegWarning;
  if (setjmp(err.jump)) {
    jpeg_destroy_decompress(&cinfo);
    return false;
  }
  jpeg_create_decompress(&cinfo);
  jpeg_stdio_src(&cinfo, file);
  jpeg_read_header(&cinfo, TRUE);
  const bool grey = cinfo.jpeg_color_space == JCS_GRAYSCALE;
  if (!grey && cinfo.jpeg_color_space != JCS_YCbCr) {
    std::snprintf(err.message, sizeof err.message,
                  "its colour space is not YCbCr or grey (libjpeg's J_COLOR_SPACE %d)",
                  static_cast<int>(cinfo.jpeg_color_space));
    jpeg_destroy_decompress(&cinfo);
    return false;
  }
  cinfo.out_color_space = grey ? JCS_GRAYSCALE : JCS_YCbCr;  // no conversion to RGB
  jpeg_start_decompress(&cinfo);
  ycc.create(static_cast<int>(cinfo.output_height), static_cast<int>(cinfo.output_width),
             grey ? CV_8UC1 : CV_8UC3);
  while (cinfo.output_scanline < cinfo.output_height) {
    JSAMPROW row = ycc.ptr<JSAMPLE>(static_cast<int>(cinfo.output_scanline));
    jpeg_read_scanlines(&cinfo, &row, 1);
  }
  jpeg_finish_decompress(&cinfo);
  jpeg_destroy_decompress(&cinfo);
  return true;
}

}  // namespace

cv::Mat ReadJpegExactColour(const std::string& path) {
  std::unique_ptr<std::FILE, int (*)(std::FILE*)> file(std::fopen(path.c_str(), "rb"), &std::fclose);
  Require(file != nullptr, "cannot open JPEG '" + path + "'");
  JpegErrorManager err;
  cv::Mat ycc;
  const bool decoded = DecodeYcc(file.get(), err, ycc);  // before the message reads err.message
  Require(decoded, "'" + path + "' is not a readable JPEG: " + err.message);
  Require(ycc.rows > 0 && ycc.cols > 0, "'" + path + "' is an empty JPEG");
  cv::Mat code(ycc.size(), CV_32FC3);
  for (int y = 0; y < ycc.rows; ++y)
    for (int x = 0; x < ycc.cols; ++x) {
      if (ycc.channels() == 1) {
        const float g = ycc.at<uint8_t>(y, x);
        code.at<cv::Vec3f>(y, x) = {g, g, g};
        continue;
      }
      const cv::Vec3b p = ycc.at<cv::Vec3b>(y, x);
      const double l = p[0], cb = p[1] - 128.0, cr = p[2] - 128.0;
      auto clamp = [](double v) { return static_cast<float>(std::clamp(v, 0.0, 255.0)); };
      code.at<cv::Vec3f>(y, x) = {clamp(l + kJfifCrR * cr), clamp(l - kJfifCbG * cb - kJfifCrG * cr),
                                  clamp(l + kJfifCbB * cb)};
    }
  return SrgbToLinear(code / 255.0);
}

}  // namespace lgtsim::calibration
