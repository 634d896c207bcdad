#include "core/image.h"

#include <OpenImageIO/imageio.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <vector>
#include <sstream>
#include <unistd.h>

#include "core/error.h"
#include "core/text_io.h"

namespace lgtsim {
namespace {

std::string Extension(const std::string& path) {
  std::string ext = std::filesystem::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  return ext;
}

std::string Bytes(long long n) {
  std::ostringstream s;
  if (n >= (1LL << 30)) s << double(n) / (1LL << 30) << " GiB";
  else if (n >= (1LL << 20)) s << double(n) / (1LL << 20) << " MiB";
  else s << n << " bytes";
  return s.str();
}

// The byte offset where a PFM's pixels start (after its three header lines).
long long PfmHeaderBytes(const std::string& path) {
  // "PF\n", "W H\n", "scale\n": four whitespace-separated tokens and one
  // whitespace character after the last.
  std::ifstream in(path, std::ios::binary);
  long long offset = 0;
  int tokens = 0;
  char c;
  bool in_token = false;
  while (tokens < 4 && in.get(c)) {
    ++offset;
    const bool space = std::isspace(static_cast<unsigned char>(c));
    if (!space && !in_token) in_token = true;
    if (space && in_token) in_token = false, ++tokens;
  }
  return offset;
}

// True when the last 4 KiB of a JPEG hold its end-of-image marker FF D9.
bool JpegHasEnd(const std::string& path, long long size) {
  std::ifstream in(path, std::ios::binary);
  const long long tail = std::min<long long>(size, 4096);
  in.seekg(size - tail);
  std::string buf(static_cast<size_t>(tail), '\0');
  in.read(buf.data(), tail);
  for (long long i = tail - 2; i >= 0; --i)
    if (static_cast<unsigned char>(buf[i]) == 0xFF && static_cast<unsigned char>(buf[i + 1]) == 0xD9) return true;
  return false;
}

}  // namespace

ImageFileInfo ProbeImage(const std::string& path) {
  Require(std::filesystem::is_regular_file(path), "cannot read '" + path + "': no such file");
  std::error_code ec;
  const long long size = static_cast<long long>(std::filesystem::file_size(path, ec));
  Require(!ec, "cannot read '" + path + "': " + ec.message());
  auto in = OIIO::ImageInput::open(path);
  if (!in) {
    const std::string why = OIIO::geterror();
    throw Error("cannot read '" + path + "': " + (why.empty() ? "not an image file this program reads" : why));
  }
  const OIIO::ImageSpec& spec = in->spec();
  ImageFileInfo info;
  info.width = spec.width;
  info.height = spec.height;
  info.channels = spec.nchannels;
  info.is_float = spec.format.is_floating_point();
  info.bits = static_cast<int>(spec.format.size() * 8);
  const std::string format = in->format_name();
  in->close();
  Require(info.width > 0 && info.height > 0 && info.channels > 0, "cannot read '" + path + "': empty image");
  const long long pixels = static_cast<long long>(info.width) * info.height;
  const long long float_bytes = pixels * info.channels * 4;
  const std::string declared = std::to_string(info.width) + "x" + std::to_string(info.height) + " with " +
                               std::to_string(info.channels) + " channels";
  Require(pixels <= kMaxImagePixels && float_bytes <= kMaxImageBytes,
          "cannot read '" + path + "': its header declares " + declared + " (" + Bytes(float_bytes) +
              " as float), over the limit of " + std::to_string(kMaxImagePixels) + " pixels and " +
              Bytes(kMaxImageBytes));
  const long long stored = pixels * info.channels * (info.bits / 8);
  if (format == "pfm") {
    const long long body = size - PfmHeaderBytes(path);
    Require(body >= stored, "cannot read '" + path + "': truncated: its header declares " + declared + " (" +
                                std::to_string(stored) + " bytes of pixels) but " +
                                std::to_string(std::max(0LL, body)) + " bytes follow the header");
  } else if (format == "png") {
    Require(stored <= 1032 * size + (1 << 20),
            "cannot read '" + path + "': its header declares " + declared + ", more than a " + Bytes(size) +
                " PNG can hold (deflate compresses at most 1032:1): the file is corrupt or truncated");
  } else if (format == "jpeg") {
    Require(JpegHasEnd(path, size),
            "cannot read '" + path + "': truncated JPEG (no end-of-image marker)");
  }
  return info;
}

float SrgbToLinear(float v) {
  return v <= 0.04045f ? v / 12.92f : std::pow((v + 0.055f) / 1.055f, 2.4f);
}

float LinearToSrgb(float v) {
  return v <= 0.0031308f ? 12.92f * v : 1.055f * std::pow(v, 1.0f / 2.4f) - 0.055f;
}

static cv::Mat MapValues(const cv::Mat& in, float (*f)(float)) {
  Require(in.depth() == CV_32F, "colour conversion needs a float image");
  cv::Mat out = in.clone();
  float* p = out.ptr<float>();
  const size_t n = out.total() * out.channels();
  for (size_t i = 0; i < n; ++i) p[i] = f(p[i]);
  return out;
}

cv::Mat SrgbToLinear(const cv::Mat& encoded) {
  return MapValues(encoded, static_cast<float (*)(float)>(&SrgbToLinear));
}
cv::Mat LinearToSrgb(const cv::Mat& linear) {
  return MapValues(linear, static_cast<float (*)(float)>(&LinearToSrgb));
}

cv::Mat ReadRaw(const std::string& path, bool integer_values) {
  ProbeImage(path);  // sizes against the file and the memory limit, before allocating
  auto in = OIIO::ImageInput::open(path);
  if (!in) {
    throw Error("cannot read '" + path + "': " + OIIO::geterror());
  }
  const OIIO::ImageSpec& spec = in->spec();
  Require(spec.width > 0 && spec.height > 0 && spec.nchannels > 0,
          "cannot read '" + path + "': empty image");
  cv::Mat out(spec.height, spec.width, CV_MAKETYPE(CV_32F, spec.nchannels));
  if (!in->read_image(0, 0, 0, spec.nchannels, OIIO::TypeDesc::FLOAT, out.ptr<float>())) {
    const std::string why = in->geterror();
    throw Error("cannot read '" + path + "': " + (why.empty() ? "the pixel data is truncated or corrupt" : why));
  }
  if (integer_values && !spec.format.is_floating_point()) {
    const double full_scale = spec.format.basetype == OIIO::TypeDesc::UINT8 ? 255.0 : 65535.0;
    if (spec.format.basetype == OIIO::TypeDesc::UINT8 || spec.format.basetype == OIIO::TypeDesc::UINT16)
      out *= full_scale;
  }
  in->close();
  return out;
}

cv::Mat ReadColor(const std::string& path) {
  // Peek at the pixel format to decide on sRGB decoding.
  Require(std::filesystem::exists(path), "cannot read '" + path + "': no such file");
  auto in = OIIO::ImageInput::open(path);
  if (!in) throw Error("cannot read '" + path + "': " + OIIO::geterror());
  const bool integer = !in->spec().format.is_floating_point();
  in->close();
  cv::Mat raw = ReadRaw(path);
  cv::Mat rgb;
  switch (raw.channels()) {
    case 1: cv::merge(std::vector<cv::Mat>{raw, raw, raw}, rgb); break;
    case 2: {
      cv::Mat ch[2];
      cv::split(raw, ch);
      cv::merge(std::vector<cv::Mat>{ch[0], ch[0], ch[0]}, rgb);
      break;
    }
    case 3: rgb = raw; break;
    default: {
      std::vector<cv::Mat> ch;
      cv::split(raw, ch);
      cv::merge(std::vector<cv::Mat>{ch[0], ch[1], ch[2]}, rgb);
    }
  }
  if (integer) rgb = SrgbToLinear(rgb);
  for (int r = 0; r < rgb.rows; ++r) {
    const float* p = rgb.ptr<float>(r);
    for (int i = 0; i < rgb.cols * 3; ++i)
      Require(std::isfinite(p[i]), "colour image '" + path + "' has a non-finite value");
  }
  return rgb;
}

bool IsEightBitPath(const std::string& path) {
  const std::string e = Extension(path);
  return e == ".png" || e == ".jpg" || e == ".jpeg";
}

bool IsWritableImagePath(const std::string& path) {
  const std::string e = Extension(path);
  return IsEightBitPath(path) || e == ".exr" || e == ".tif" || e == ".tiff" || e == ".pfm";
}

void RequireWritableImagePath(const std::string& path) {
  Require(IsWritableImagePath(path), "cannot write '" + path +
                                         "': unknown output extension (use .png, .jpg, .exr, .tif or .pfm)");
  const auto dir = std::filesystem::path(path).parent_path();
  Require(dir.empty() || std::filesystem::is_directory(dir),
          "cannot write '" + path + "': folder '" + dir.string() + "' does not exist");
}

void WriteImage(const std::string& path, const cv::Mat& image, bool encode_srgb, int jpeg_quality) {
  RequireWritableImagePath(path);
  Require(!image.empty(), "cannot write '" + path + "': empty image");
  Require(image.depth() == CV_32F, "cannot write '" + path + "': image is not float");
  cv::Mat data = image.isContinuous() ? image : image.clone();
  const bool eight_bit = IsEightBitPath(path);
  if (eight_bit) {
    if (encode_srgb) data = LinearToSrgb(data);
    cv::Mat clamped;
    cv::min(cv::max(data, 0.0), 1.0, clamped);
    data = clamped;
  }
  OIIO::ImageSpec spec(data.cols, data.rows, data.channels(),
                       eight_bit ? OIIO::TypeDesc::UINT8 : OIIO::TypeDesc::FLOAT);
  if (Extension(path) == ".jpg" || Extension(path) == ".jpeg")
    spec.attribute("Compression", "jpeg:" + std::to_string(jpeg_quality));
  if (!eight_bit && Extension(path) == ".exr") spec.attribute("compression", "zip");

  // Write beside the target, then rename: no partial file on failure.
  const std::filesystem::path target(path);
  const std::string tmp = (target.parent_path() / ("." + target.stem().string() + ".tmp" +
                                                   std::to_string(::getpid()) + target.extension().string()))
                              .string();
  const RegisteredTemporary registered(tmp);  // unlinked if a signal ends the process mid-write
  auto out = OIIO::ImageOutput::create(tmp);
  if (!out) throw Error("cannot write '" + path + "': " + OIIO::geterror());
  bool ok = out->open(tmp, spec) &&
            out->write_image(OIIO::TypeDesc::FLOAT, data.ptr<float>()) && out->close();
  if (!ok) {
    const std::string why = out->geterror();
    out.reset();
    std::remove(tmp.c_str());
    throw Error("cannot write '" + path + "': " + why);
  }
  out.reset();
  CommitWrittenFile(tmp, path);
}

cv::Mat EncodeEightBit(const cv::Mat& linear) {
  Require(linear.type() == CV_32FC3 || linear.type() == CV_32FC1, "EncodeEightBit needs a float image");
  const cv::Mat encoded = LinearToSrgb(linear);
  cv::Mat out(encoded.size(), CV_MAKETYPE(CV_8U, encoded.channels()));
  const int n = encoded.cols * encoded.channels();
  for (int r = 0; r < encoded.rows; ++r) {
    const float* p = encoded.ptr<float>(r);
    uchar* q = out.ptr<uchar>(r);
    // OpenImageIO's float -> uint8: clamp(v * 255 + 0.5) truncated, i.e. round half up.
    for (int i = 0; i < n; ++i) {
      const float v = std::isfinite(p[i]) ? std::min(std::max(p[i], 0.0f), 1.0f) : 0.0f;
      q[i] = static_cast<uchar>(v * 255.0f + 0.5f);
    }
  }
  return out;
}

cv::Mat DecodeEightBit(const cv::Mat& encoded) {
  Require(encoded.depth() == CV_8U, "DecodeEightBit needs an 8-bit image");
  cv::Mat f;
  encoded.convertTo(f, CV_32F, 1.0 / 255.0);
  return SrgbToLinear(f);
}

cv::Mat ReadEightBit(const std::string& path) {
  Require(std::filesystem::is_regular_file(path), "cannot read '" + path + "': no such file");
  bool eight_bit = false;
  {
    auto in = OIIO::ImageInput::open(path);
    if (!in) throw Error("cannot read '" + path + "': " + OIIO::geterror());
    eight_bit = in->spec().format.basetype == OIIO::TypeDesc::UINT8;
    in->close();
  }
  if (!eight_bit) return EncodeEightBit(ReadColor(path));
  const cv::Mat raw = ReadRaw(path, /*integer_values=*/true);
  std::vector<cv::Mat> ch;
  cv::split(raw, ch);
  cv::Mat rgb;
  if (ch.size() <= 2)
    cv::merge(std::vector<cv::Mat>{ch[0], ch[0], ch[0]}, rgb);
  else
    cv::merge(std::vector<cv::Mat>{ch[0], ch[1], ch[2]}, rgb);
  cv::Mat out;
  rgb.convertTo(out, CV_8U);  // the stored integers, exactly
  return out;
}

bool IsJpegPath(const std::string& path) {
  std::string ext = std::filesystem::path(path).extension().string();
  for (char& ch : ext) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
  return ext == ".jpg" || ext == ".jpeg";
}

}  // namespace lgtsim
