#include "calibration/jpeg_colour.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <csetjmp>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iterator>
#include <memory>
#include <vector>

#include <jpeglib.h>
#include <opencv2/imgproc.hpp>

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

struct Plane {
  cv::Mat samples;
  int h_factor = 1, v_factor = 1;  // its subsampling: the image's size over the plane's
};

// The component planes (CV_32F, levels, before colour conversion) of a JPEG
// in memory, from its coefficients dequantised with its own tables and
// inverse-transformed in floating point, each plane at its own (possibly
// subsampled) size; false with `err.message` on failure.
bool DecodePlanes(const std::vector<uint8_t>& bytes, JpegErrorManager& err, std::vector<Plane>& planes,
                  JpegQuantisation& q, cv::Size& size) {
  jpeg_decompress_struct cinfo;
  cinfo.err = jpeg_std_error(&err.pub);
  err.pub.error_exit = JpegErrorExit;
  err.pub.emit_message = JpegWarning;
  if (setjmp(err.jump)) {
    jpeg_destroy_decompress(&cinfo);
    return false;
  }
  jpeg_create_decompress(&cinfo);
  jpeg_mem_src(&cinfo, const_cast<unsigned char*>(bytes.data()), static_cast<unsigned long>(bytes.size()));
  jpeg_read_header(&cinfo, TRUE);
  q.grey = cinfo.jpeg_color_space == JCS_GRAYSCALE;
  if ((!q.grey && cinfo.jpeg_color_space != JCS_YCbCr) || (!q.grey && cinfo.num_components != 3)) {
    std::snprintf(err.message, sizeof err.message,
                  "its colour space is not YCbCr or grey (libjpeg's J_COLOR_SPACE %d)",
                  static_cast<int>(cinfo.jpeg_color_space));
    jpeg_destroy_decompress(&cinfo);
    return false;
  }
  jvirt_barray_ptr* coefficients = jpeg_read_coefficients(&cinfo);
  size = cv::Size(static_cast<int>(cinfo.image_width), static_cast<int>(cinfo.image_height));
  for (int ci = 0; ci < cinfo.num_components; ++ci) {
    const jpeg_component_info& comp = cinfo.comp_info[ci];
    if (comp.quant_table == nullptr) {
      std::snprintf(err.message, sizeof err.message, "component %d has no quantisation table", ci);
      jpeg_destroy_decompress(&cinfo);
      return false;
    }
    const UINT16* qt = comp.quant_table->quantval;  // natural order, as the coefficients
    const int bw = static_cast<int>(comp.width_in_blocks), bh = static_cast<int>(comp.height_in_blocks);
    cv::Mat plane(8 * bh, 8 * bw, CV_32F), block(8, 8, CV_32F), samples;
    for (int by = 0; by < bh; ++by) {
      JBLOCKARRAY row = (*cinfo.mem->access_virt_barray)(
          reinterpret_cast<j_common_ptr>(&cinfo), coefficients[ci], static_cast<JDIMENSION>(by), 1, FALSE);
      for (int bx = 0; bx < bw; ++bx) {
        for (int k = 0; k < 64; ++k)
          block.at<float>(k / 8, k % 8) = static_cast<float>(row[0][bx][k] * qt[k]);
        cv::idct(block, samples);  // JPEG's DCT is the orthonormal one: DC = 8 x the block mean
        samples.copyTo(plane(cv::Rect(8 * bx, 8 * by, 8, 8)));
      }
    }
    plane = plane(cv::Rect(0, 0, static_cast<int>(comp.downsampled_width),
                           static_cast<int>(comp.downsampled_height)))
                .clone() +
            128.0;
    cv::min(cv::max(plane, 0.0), 255.0, plane);  // the decoder's range limit
    planes.push_back(
        {plane, cinfo.max_h_samp_factor / comp.h_samp_factor, cinfo.max_v_samp_factor / comp.v_samp_factor});
    if (ci == 0) {
      q.luma_dc = qt[0];
    } else {
      q.chroma_dc = std::max(q.chroma_dc, static_cast<int>(qt[0]));
      q.chroma_subsampling_h = std::max(q.chroma_subsampling_h, planes.back().h_factor);
      q.chroma_subsampling_v = std::max(q.chroma_subsampling_v, planes.back().v_factor);
    }
  }
  jpeg_finish_decompress(&cinfo);
  jpeg_destroy_decompress(&cinfo);
  return true;
}

// One axis of libjpeg's upsampling: by 2 its "fancy" one (each output sample
// 3/4 of the nearer input and 1/4 of the next, the edges replicated), which
// is OpenCV's linear resize with pixel centres at half-integers; other
// factors replicate, as libjpeg's int_upsample does.
cv::Mat UpsampleAxis(const cv::Mat& plane, int factor, bool horizontal) {
  if (factor == 1) return plane;
  const cv::Size to =
      horizontal ? cv::Size(plane.cols * factor, plane.rows) : cv::Size(plane.cols, plane.rows * factor);
  cv::Mat out;
  cv::resize(plane, out, to, 0, 0, factor == 2 ? cv::INTER_LINEAR : cv::INTER_NEAREST);
  return out;
}

}  // namespace

std::array<double, 3> FlatAreaLevelError(const JpegQuantisation& q) {
  const double y = q.luma_dc / (8 * std::sqrt(12.0)), c = q.chroma_dc / (8 * std::sqrt(12.0));
  return {std::hypot(y, kJfifCrR * c), std::hypot(y, std::hypot(kJfifCbG, kJfifCrG) * c),
          std::hypot(y, kJfifCbB * c)};
}

JpegDecoded DecodeJpegExactColour(const std::vector<uint8_t>& bytes, const std::string& name) {
  JpegErrorManager err;
  std::vector<Plane> planes;
  JpegDecoded out;
  cv::Size size;
  const bool decoded =
      DecodePlanes(bytes, err, planes, out.quantisation, size);  // before reading err.message
  RequireInput(decoded, name + " is not a readable JPEG: " + err.message);
  RequireInput(size.width > 0 && size.height > 0, name + " is an empty JPEG");
  std::vector<cv::Mat> full;
  for (const Plane& p : planes)
    full.push_back(UpsampleAxis(UpsampleAxis(p.samples, p.h_factor, true), p.v_factor,
                                false)(cv::Rect(0, 0, size.width, size.height)));
  cv::Mat code(size, CV_32FC3);
  for (int y = 0; y < size.height; ++y)
    for (int x = 0; x < size.width; ++x) {
      const float l = full[0].at<float>(y, x);
      if (full.size() == 1) {
        code.at<cv::Vec3f>(y, x) = {l, l, l};
        continue;
      }
      const double cb = full[1].at<float>(y, x) - 128.0, cr = full[2].at<float>(y, x) - 128.0;
      auto clamp = [](double v) { return static_cast<float>(std::clamp(v, 0.0, 255.0)); };
      code.at<cv::Vec3f>(y, x) = {clamp(l + kJfifCrR * cr), clamp(l - kJfifCbG * cb - kJfifCrG * cr),
                                  clamp(l + kJfifCbB * cb)};
    }
  out.linear = SrgbToLinear(code / 255.0);
  return out;
}

JpegDecoded ReadJpegExactColour(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  RequireInput(in.good(), "cannot open JPEG '" + path + "'");
  const std::vector<uint8_t> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  return DecodeJpegExactColour(bytes, "'" + path + "'");
}

}  // namespace lgtsim::calibration
