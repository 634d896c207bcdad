// Image files and colour encoding. Images live in memory as OpenCV matrices:
// colour as CV_32FC3 in *linear* light, RGB channel order, values nominally in
// [0, 1]; single-channel maps (depth, plane index) as CV_32FC1 / CV_8UC1.
// Files are read and written with OpenImageIO: 8-bit formats (PNG, JPEG) are
// taken to be sRGB-encoded and are decoded on read / encoded on write; float
// formats (EXR, PFM, float TIFF) hold linear values as they are. WriteImage
// writes to a temporary file beside the target and renames it into place, so a
// failure never leaves a partial output. Errors throw lgtsim::Error.
#pragma once
#include <opencv2/core.hpp>
#include <string>
#include <utility>
#include <vector>

#include "core/text_io.h"

namespace lgtsim {

// sRGB transfer function (IEC 61966-2-1), per value.
float SrgbToLinear(float encoded);
float LinearToSrgb(float linear);
// Whole-image versions (any number of channels, CV_32F).
cv::Mat SrgbToLinear(const cv::Mat& encoded);
cv::Mat LinearToSrgb(const cv::Mat& linear);

// What an image file's header declares, checked before any pixel is read:
// the size is refused when it exceeds the memory limit below, when it is more
// than the file's length can hold (PFM: its exact byte count; PNG: deflate's
// 1032:1 bound), and a JPEG without its end-of-image marker is refused as
// truncated.
struct ImageFileInfo {
  int width = 0, height = 0, channels = 0;
  bool is_float = false;  // float or half samples
  int bits = 0;           // bits per sample (8, 16, 32, ...)
};
// The memory limit on one image read: at most kMaxImagePixels pixels (8192 x
// 6144 is 50 M) and kMaxImageBytes as float samples.
inline constexpr long long kMaxImagePixels = 1LL << 28;
inline constexpr long long kMaxImageBytes = 4LL << 30;
ImageFileInfo ProbeImage(const std::string& path);

// Reads every channel of a file as float, unchanged (no colour decoding).
// Integer files are scaled to [0, 1], or with `integer_values` give the
// integers stored (a 16-bit depth PNG in millimetres). Rows top to bottom.
cv::Mat ReadRaw(const std::string& path, bool integer_values = false);

// Reads a colour image as linear RGB (CV_32FC3): grey is replicated, alpha is
// dropped, 8/16-bit files are sRGB-decoded.
cv::Mat ReadColor(const std::string& path);

// True for the extensions WriteImage can write: .png .jpg .jpeg .exr .tif .tiff .pfm .npy
bool IsWritableImagePath(const std::string& path);
// True when `path` names an 8-bit (sRGB-encoded) format: .png .jpg .jpeg.
bool IsEightBitPath(const std::string& path);

// Text attributes stored in the file where its format has room (EXR and TIFF
// headers, PNG text chunks, JPEG comments via OpenImageIO), e.g. "Software",
// "ImageDescription"; PFM and .npy have none.
using ImageMetadata = std::vector<std::pair<std::string, std::string>>;

// Writes a linear float image (1 or 3 channels). 8-bit formats are sRGB
// encoded (unless `encode_srgb` is false: then values are stored as they are,
// for maps and for images already encoded), clamped to [0, 1], rounded; float
// formats store the values. JPEG uses `jpeg_quality`. PFM and .npy are
// written by lgtsim itself (WritePfm, WriteNpy), the rest by OpenImageIO.
void WriteImage(const std::string& path, const cv::Mat& image, bool encode_srgb = true, int jpeg_quality = 95,
                const ImageMetadata& metadata = {});
// The same, left in its temporary until the returned file is committed.
PendingFile WriteImagePending(const std::string& path, const cv::Mat& image, bool encode_srgb = true,
                              int jpeg_quality = 95, const ImageMetadata& metadata = {});

// The standard Portable Float Map: "PF" (3 channels) or "Pf" (1), "W H", the
// scale -1 (negative: little-endian), then float32 rows bottom to top.
void WritePfmFile(const std::string& file, const cv::Mat& image);
// NumPy's .npy format 1.0: the magic "\x93NUMPY", version 1.0, a little-endian
// uint16 header length, the header dict {'descr': '<f4', 'fortran_order':
// False, 'shape': (H, W, 3), } (or (H, W) for one channel) padded with spaces
// and a newline to a multiple of 64 bytes, then float32 row-major data:
// numpy.load reads it as an (H, W, 3) float32 array of linear RGB.
void WriteNpyFile(const std::string& file, const cv::Mat& image);
// Reads a .npy file of float32 or float64, shape (H, W) or (H, W, C), C-order.
cv::Mat ReadNpy(const std::string& path);

// Throws unless `path` can be written by WriteImage: a known extension
// (OpenImageIO's writer for it present: the one on this system is asked), an
// existing folder that is writable. Call before long work so a bad output
// name fails at once.
void RequireWritableImagePath(const std::string& path);

// 8-bit sRGB in memory, as the files hold it (what metrics and JPEG codecs
// see). Linear-light CV_32FC3 (or C1) -> CV_8U sRGB, exactly as WriteImage
// stores a PNG (encode, clamp to [0, 1], round half up), so in-memory
// metrics equal those of the written files.
cv::Mat EncodeEightBit(const cv::Mat& linear);
// One value's 8-bit code in EncodeEightBit (0 for NaN and infinities).
unsigned char EightBitCode(float linear);
// Reads an image file as the CV_8UC3 RGB values a metric sees: 8-bit files
// as stored (grey replicated, alpha dropped); 16-bit and float files are
// decoded to linear light and encoded with EncodeEightBit.
cv::Mat ReadEightBit(const std::string& path);
// The inverse of EncodeEightBit's encoding: CV_8UC3 sRGB -> linear CV_32FC3.
cv::Mat DecodeEightBit(const cv::Mat& encoded);

// True when `path` ends in .jpg or .jpeg (any case): the file went through JPEG.
bool IsJpegPath(const std::string& path);

}  // namespace lgtsim
