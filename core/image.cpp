#include "core/image.h"

#include <OpenImageIO/filesystem.h>
#include <OpenImageIO/imageio.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <unistd.h>
#include <algorithm>
#include <array>
#include <bit>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>
#include <vector>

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
  if (n >= (1LL << 30))
    s << double(n) / (1LL << 30) << " GiB";
  else if (n >= (1LL << 20))
    s << double(n) / (1LL << 20) << " MiB";
  else
    s << n << " bytes";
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
    if (static_cast<unsigned char>(buf[i]) == 0xFF && static_cast<unsigned char>(buf[i + 1]) == 0xD9)
      return true;
  return false;
}

// A .npy file's header: element size, shape and where the data start.
struct NpyHeader {
  int element_bytes = 0;
  std::vector<long long> shape;
  long long data_offset = 0;
};

NpyHeader ReadNpyHeader(const std::string& path, long long file_size) {
  std::ifstream in(path, std::ios::binary);
  char magic[10] = {};
  in.read(magic, 10);
  const std::string bad = "cannot read '" + path + "': ";
  RequireInput(in.gcount() == 10 && std::string(magic, 6) == "\x93NUMPY",
               bad + "not a .npy file (no \\x93NUMPY magic)");
  const int major = static_cast<unsigned char>(magic[6]);
  long long header_len = static_cast<unsigned char>(magic[8]) | (static_cast<unsigned char>(magic[9]) << 8);
  long long offset = 10;
  if (major >= 2) {  // versions 2 and 3: a 4-byte length
    char more[2];
    in.read(more, 2);
    header_len |= (static_cast<long long>(static_cast<unsigned char>(more[0])) << 16) |
                  (static_cast<long long>(static_cast<unsigned char>(more[1])) << 24);
    offset = 12;
  }
  RequireInput(header_len > 0 && header_len < (1 << 20) && offset + header_len <= file_size,
               bad + "truncated .npy header");
  std::string h(static_cast<size_t>(header_len), '\0');
  in.read(h.data(), header_len);
  NpyHeader n;
  n.data_offset = offset + header_len;
  if (h.find("'<f4'") != std::string::npos)
    n.element_bytes = 4;
  else if (h.find("'<f8'") != std::string::npos)
    n.element_bytes = 8;
  RequireInput(n.element_bytes > 0,
               bad + "a .npy image must hold little-endian float32 or float64 ('<f4', '<f8')");
  RequireInput(h.find("'fortran_order': False") != std::string::npos,
               bad + "a .npy image must be in C order");
  const auto open = h.find('(', h.find("'shape'")), close = h.find(')', open);
  RequireInput(open != std::string::npos && close != std::string::npos, bad + "no shape in the .npy header");
  std::stringstream dims(h.substr(open + 1, close - open - 1));
  std::string item;
  while (std::getline(dims, item, ',')) {
    if (item.find_first_not_of(' ') == std::string::npos) continue;
    long long d = -1;
    try {
      d = std::stoll(item);
    } catch (const std::exception&) {
    }
    RequireInput(d > 0 && d <= (1LL << 31), bad + "bad .npy shape dimension '" + item + "'");
    n.shape.push_back(d);
  }
  RequireInput(n.shape.size() == 2 || (n.shape.size() == 3 && n.shape[2] <= 4),
               bad + "a .npy image has shape (H, W) or (H, W, C) with C <= 4");
  return n;
}

}  // namespace

ImageFileInfo ProbeImage(const std::string& path) {
  RequireInput(std::filesystem::is_regular_file(path), "cannot read '" + path + "': no such file");
  std::error_code ec;
  const long long size = static_cast<long long>(std::filesystem::file_size(path, ec));
  RequireInput(!ec, "cannot read '" + path + "': " + ec.message());
  if (Extension(path) == ".npy") {
    const NpyHeader n = ReadNpyHeader(path, size);
    ImageFileInfo info{static_cast<int>(n.shape[1]), static_cast<int>(n.shape[0]),
                       n.shape.size() == 3 ? static_cast<int>(n.shape[2]) : 1, true, n.element_bytes * 8};
    const long long pixels = n.shape[0] * n.shape[1];
    RequireInput(pixels <= kMaxImagePixels && pixels * info.channels * 4 <= kMaxImageBytes,
                 "cannot read '" + path + "': its header declares " + std::to_string(info.width) + "x" +
                     std::to_string(info.height) + ", over the limit of " + std::to_string(kMaxImagePixels) +
                     " pixels");
    RequireInput(size - n.data_offset >= pixels * info.channels * n.element_bytes,
                 "cannot read '" + path + "': truncated: the header declares more data than the file holds");
    return info;
  }
  // Before OpenImageIO: its JPEG reader may fail on a truncated file's header
  // with libjpeg's text, which names no cause.
  RequireInput(!IsJpegPath(path) || JpegHasEnd(path, size),
               "cannot read '" + path + "': truncated JPEG (no end-of-image marker)");
  auto in = OIIO::ImageInput::open(path);
  if (!in) {
    const std::string why = OIIO::geterror();
    throw InputError("cannot read '" + path +
                     "': " + (why.empty() ? "not an image file this program reads" : why));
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
  RequireInput(info.width > 0 && info.height > 0 && info.channels > 0,
               "cannot read '" + path + "': empty image");
  const long long pixels = static_cast<long long>(info.width) * info.height;
  const long long float_bytes = pixels * info.channels * 4;
  const std::string declared = std::to_string(info.width) + "x" + std::to_string(info.height) + " with " +
                               std::to_string(info.channels) + " channels";
  RequireInput(pixels <= kMaxImagePixels && float_bytes <= kMaxImageBytes,
               "cannot read '" + path + "': its header declares " + declared + " (" + Bytes(float_bytes) +
                   " as float), over the limit of " + std::to_string(kMaxImagePixels) + " pixels and " +
                   Bytes(kMaxImageBytes));
  const long long stored = pixels * info.channels * (info.bits / 8);
  if (format == "pfm") {
    const long long body = size - PfmHeaderBytes(path);
    RequireInput(body >= stored, "cannot read '" + path + "': truncated: its header declares " + declared +
                                     " (" + std::to_string(stored) + " bytes of pixels) but " +
                                     std::to_string(std::max(0LL, body)) + " bytes follow the header");
  } else if (format == "png") {
    RequireInput(stored <= 1032 * size + (1 << 20),
                 "cannot read '" + path + "': its header declares " + declared + ", more than a " +
                     Bytes(size) +
                     " PNG can hold (deflate compresses at most 1032:1): the file is corrupt or truncated");
  } else if (format == "jpeg") {
    RequireInput(JpegHasEnd(path, size),
                 "cannot read '" + path + "': truncated JPEG (no end-of-image marker)");
  }
  return info;
}

float SrgbToLinear(float v) { return v <= 0.04045f ? v / 12.92f : std::pow((v + 0.055f) / 1.055f, 2.4f); }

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

cv::Mat ReadNpy(const std::string& path) {
  const ImageFileInfo info = ProbeImage(path);
  RequireInput(Extension(path) == ".npy",
               "cannot read '" + path + "' as .npy: the name does not end in .npy");
  std::error_code ec;
  const NpyHeader n = ReadNpyHeader(path, static_cast<long long>(std::filesystem::file_size(path, ec)));
  std::ifstream in(path, std::ios::binary);
  in.seekg(n.data_offset);
  const size_t count = static_cast<size_t>(info.width) * info.height * info.channels;
  cv::Mat out(info.height, info.width, CV_MAKETYPE(CV_32F, info.channels));
  if (n.element_bytes == 4) {
    in.read(reinterpret_cast<char*>(out.ptr<float>()), static_cast<std::streamsize>(count * 4));
  } else {
    std::vector<double> d(count);
    in.read(reinterpret_cast<char*>(d.data()), static_cast<std::streamsize>(count * 8));
    for (size_t i = 0; i < count; ++i) out.ptr<float>()[i] = static_cast<float>(d[i]);
  }
  RequireInput(static_cast<bool>(in), "cannot read '" + path + "': truncated .npy data");
  return out;
}

cv::Mat ReadRaw(const std::string& path, bool integer_values) {
  ProbeImage(path);  // sizes against the file and the memory limit, before allocating
  if (Extension(path) == ".npy") return ReadNpy(path);
  auto in = OIIO::ImageInput::open(path);
  if (!in) {
    throw InputError("cannot read '" + path + "': " + OIIO::geterror());
  }
  const OIIO::ImageSpec& spec = in->spec();
  RequireInput(spec.width > 0 && spec.height > 0 && spec.nchannels > 0,
               "cannot read '" + path + "': empty image");
  cv::Mat out(spec.height, spec.width, CV_MAKETYPE(CV_32F, spec.nchannels));
  if (!in->read_image(0, 0, 0, spec.nchannels, OIIO::TypeDesc::FLOAT, out.ptr<float>())) {
    const std::string why = in->geterror();
    throw InputError("cannot read '" + path +
                     "': " + (why.empty() ? "the pixel data is truncated or corrupt" : why));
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
  const bool integer = !ProbeImage(path).is_float;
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
      RequireInput(std::isfinite(p[i]), "colour image '" + path + "' has a non-finite value");
  }
  return rgb;
}

bool IsEightBitPath(const std::string& path) {
  const std::string e = Extension(path);
  return e == ".png" || e == ".jpg" || e == ".jpeg";
}

bool IsWritableImagePath(const std::string& path) {
  const std::string e = Extension(path);
  return IsEightBitPath(path) || e == ".exr" || e == ".tif" || e == ".tiff" || e == ".pfm" || e == ".npy";
}

void RequireWritableImagePath(const std::string& path) {
  Require(IsWritableImagePath(path),
          "cannot write '" + path + "': unknown output extension (use .png, .jpg, .exr, .tif, .pfm or .npy)");
  const std::string e = Extension(path);
  if (e != ".pfm" && e != ".npy") {  // the others go through OpenImageIO: is its writer here?
    auto out = OIIO::ImageOutput::create(path);
    Require(out != nullptr, "cannot write '" + path + "': this OpenImageIO has no writer for " + e + " (" +
                                OIIO::geterror() + ")");
  }
  const auto dir = std::filesystem::path(path).parent_path();
  Require(dir.empty() || std::filesystem::is_directory(dir),
          "cannot write '" + path + "': folder '" + dir.string() + "' does not exist");
  Require(::access(dir.empty() ? "." : dir.c_str(), W_OK) == 0,
          "cannot write '" + path + "': folder '" + (dir.empty() ? std::string(".") : dir.string()) +
              "' is not writable");
  std::error_code ec;
  Require(!std::filesystem::is_directory(path, ec), "cannot write '" + path + "': it is a folder");
}

namespace {
// Writes `bytes` of `data` after `header` to `file`; throws naming `target`.
void WriteBinary(const std::string& file, const std::string& header, const char* data, size_t bytes,
                 const std::string& target) {
  WriteFileDurably(file, {header, std::string_view(data, bytes)}, target);  // removes file on failure
}

cv::Mat ContinuousFloat(const cv::Mat& image, const std::string& path) {
  Require(!image.empty() && image.depth() == CV_32F && (image.channels() == 1 || image.channels() == 3),
          "cannot write '" + path + "': a 1- or 3-channel float image is needed");
  return image.isContinuous() ? image : image.clone();
}
}  // namespace

namespace {
void WritePfmTo(const std::string& file, const cv::Mat& image, const std::string& target) {
  static_assert(std::endian::native == std::endian::little, "PFM with scale -1 is written little-endian");
  const cv::Mat data = ContinuousFloat(image, target);
  cv::Mat flipped;
  cv::flip(data, flipped, 0);  // PFM stores the bottom row first
  const std::string header = std::string(data.channels() == 3 ? "PF" : "Pf") + "\n" +
                             std::to_string(data.cols) + " " + std::to_string(data.rows) + "\n-1.0\n";
  WriteBinary(file, header, reinterpret_cast<const char*>(flipped.ptr<float>()),
              data.total() * data.elemSize(), target);
}

void WriteNpyTo(const std::string& file, const cv::Mat& image, const std::string& target) {
  static_assert(std::endian::native == std::endian::little, ".npy is written as '<f4'");
  const cv::Mat data = ContinuousFloat(image, target);
  std::string dict = "{'descr': '<f4', 'fortran_order': False, 'shape': (" + std::to_string(data.rows) +
                     ", " + std::to_string(data.cols) + (data.channels() == 3 ? ", 3), }" : "), }");
  const size_t unpadded = 10 + dict.size() + 1;  // magic, version, length; the newline
  dict += std::string((64 - unpadded % 64) % 64, ' ') + "\n";
  std::string header = "\x93NUMPY";
  header += '\x01';
  header += '\x00';
  header += static_cast<char>(dict.size() & 0xff);
  header += static_cast<char>(dict.size() >> 8);
  header += dict;
  WriteBinary(file, header, reinterpret_cast<const char*>(data.ptr<float>()), data.total() * data.elemSize(),
              target);
}
}  // namespace

void WritePfmFile(const std::string& file, const cv::Mat& image) { WritePfmTo(file, image, file); }
void WriteNpyFile(const std::string& file, const cv::Mat& image) { WriteNpyTo(file, image, file); }

PendingFile WriteImagePending(const std::string& path, const cv::Mat& image, bool encode_srgb,
                              int jpeg_quality, const ImageMetadata& metadata) {
  RequireWritableImagePath(path);
  Require(!image.empty(), "cannot write '" + path + "': empty image");
  Require(image.depth() == CV_32F, "cannot write '" + path + "': image is not float");
  const std::string tmp = TemporaryPathFor(path).string();
  const RegisteredTemporary registered(tmp);  // unlinked if a signal ends the process mid-write
  const std::string ext = Extension(path);
  if (ext == ".pfm" ||
      ext == ".npy") {  // written here: Debian's OpenImageIO cannot write PFM; none writes .npy
    ext == ".pfm" ? WritePfmTo(tmp, image, path) : WriteNpyTo(tmp, image, path);  // removes tmp on failure
    return PendingFile(tmp, path);
  }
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
  if (ext == ".jpg" || ext == ".jpeg") spec.attribute("Compression", "jpeg:" + std::to_string(jpeg_quality));
  if (!eight_bit && ext == ".exr") spec.attribute("compression", "zip");
  // Zip without OpenImageIO's default floating-point predictor, which tifffile
  // and imageio read only with imagecodecs installed (OpenCV not at all).
  if (ext == ".tif" || ext == ".tiff") {
    spec.attribute("compression", "zip");
    spec.attribute("tiff:Predictor", 1);
  }
  for (const auto& [name, value] : metadata) spec.attribute(name, value);

  // Encoded in memory (OpenImageIO's IOProxy), then written beside the target
  // by WriteFileDurably: no codec writes the disk itself, so a full disk is
  // one checked error, never a truncated file a codec did not notice (PNG) or
  // libjpeg's exit() from its stdio destination (JPEG). The caller's Commit renames.
  auto out = OIIO::ImageOutput::create(path);
  if (!out) throw RunTimeError("cannot write '" + path + "': " + OIIO::geterror());
  Require(out->supports("ioproxy") != 0, "cannot write '" + path + "': this OpenImageIO's " +
                                             out->format_name() + " writer cannot encode in memory");
  std::vector<unsigned char> encoded;
  OIIO::Filesystem::IOVecOutput memory(encoded);
  void* proxy = &memory;
  spec.attribute("oiio:ioproxy", OIIO::TypeDesc::PTR, &proxy);
  const bool ok =
      out->open(path, spec) && out->write_image(OIIO::TypeDesc::FLOAT, data.ptr<float>()) && out->close();
  if (!ok) throw RunTimeError("cannot write '" + path + "': " + out->geterror());
  out.reset();
  WriteFileDurably(tmp, {std::string_view(reinterpret_cast<const char*>(encoded.data()), encoded.size())},
                   path);
  return PendingFile(tmp, path);
}

void WriteImage(const std::string& path, const cv::Mat& image, bool encode_srgb, int jpeg_quality,
                const ImageMetadata& metadata) {
  WriteImagePending(path, image, encode_srgb, jpeg_quality, metadata).Commit();
}

uchar EightBitCode(float linear) {
  const float v = LinearToSrgb(linear);
  // OpenImageIO's float -> uint8: clamp(v * 255 + 0.5) truncated, i.e. round half up.
  const float c = std::isfinite(v) ? std::min(std::max(v, 0.0f), 1.0f) : 0.0f;
  return static_cast<uchar>(c * 255.0f + 0.5f);
}

namespace {

// EightBitCode as a table: the code is nondecreasing over the finite
// non-negative floats (ordered as their bit patterns), so it is fixed by the
// 255 values where it steps up, found by bisection over the bit patterns of
// EightBitCode itself; a bucket of the pattern's top bits (1/128 relative
// width: at most two steps) gives the code at its start, and two
// comparisons without a branch the steps inside it (a loop over them
// mispredicts: 2.4x slower). Exactly EightBitCode (core_test
// `ImageIo.EncodeEightBitTableEqualsTheFormula`), some 40x faster than a pow
// per value.
struct EightBitTable {
  static constexpr int kShift = 16;
  static constexpr uint32_t kMaxFinite = 0x7f7fffffu;
  std::array<uint32_t, 257>
      step;                   // step[k]: the least bit pattern with code >= k (k = 1..255); step[256]: none
  std::vector<uchar> bucket;  // code at the start of each bucket

  EightBitTable() {
    step[0] = 0;
    for (int k = 1; k < 256; ++k) {
      uint32_t lo = step[k - 1], hi = kMaxFinite;
      while (lo < hi) {
        const uint32_t mid = lo + (hi - lo) / 2;
        if (EightBitCode(std::bit_cast<float>(mid)) >= k)
          hi = mid;
        else
          lo = mid + 1;
      }
      step[k] = lo;
    }
    step[256] = UINT32_MAX;
    bucket.resize((kMaxFinite >> kShift) + 1);
    for (size_t b = 0; b < bucket.size(); ++b)
      bucket[b] = EightBitCode(std::bit_cast<float>(uint32_t(b << kShift)));
  }
  uchar Code(float v) const {
    const uint32_t bits = std::bit_cast<uint32_t>(v);
    if (bits > kMaxFinite) [[unlikely]]
      return bits >= 0x80000000u && bits < 0xff800000u ? 0 : EightBitCode(v);  // negative: 0; inf, NaN
    unsigned code = bucket[bits >> kShift];
    code += bits >= step[code + 1];
    code += bits >= step[code + 1];
    return static_cast<uchar>(code);
  }
};

}  // namespace

cv::Mat EncodeEightBit(const cv::Mat& linear) {
  Require(linear.type() == CV_32FC3 || linear.type() == CV_32FC1, "EncodeEightBit needs a float image");
  static const EightBitTable table;
  cv::Mat out(linear.size(), CV_MAKETYPE(CV_8U, linear.channels()));
  const int n = linear.cols * linear.channels();
  tbb::parallel_for(tbb::blocked_range<int>(0, linear.rows), [&](const tbb::blocked_range<int>& rows) {
    for (int r = rows.begin(); r < rows.end(); ++r) {  // each value on its own: the same at any thread count
      const float* p = linear.ptr<float>(r);
      uchar* q = out.ptr<uchar>(r);
      for (int i = 0; i < n; ++i) q[i] = table.Code(p[i]);
    }
  });
  return out;
}

cv::Mat DecodeEightBit(const cv::Mat& encoded) {
  Require(encoded.depth() == CV_8U, "DecodeEightBit needs an 8-bit image");
  cv::Mat f;
  encoded.convertTo(f, CV_32F, 1.0 / 255.0);
  return SrgbToLinear(f);
}

cv::Mat ReadEightBit(const std::string& path) {
  RequireInput(std::filesystem::is_regular_file(path), "cannot read '" + path + "': no such file");
  ProbeImage(path);  // sizes and a truncated JPEG, before OpenImageIO opens it
  bool eight_bit = false;
  {
    auto in = OIIO::ImageInput::open(path);
    if (!in) throw InputError("cannot read '" + path + "': " + OIIO::geterror());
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
