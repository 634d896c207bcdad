// The rounding of a JPEG decoder's colour conversion, undone.
//
// A baseline JPEG stores integer Y, Cb, Cr; libjpeg and libjpeg-turbo (and so
// OpenImageIO and OpenCV, which decode with them) turn each pixel into RGB
// with rounded table lookups (jdcolor.c): R = Y + round(1.402 Cr),
// G = Y + round(-0.34414 Cb - 0.71414 Cr), B = Y + round(1.772 Cb). For the
// few levels of chroma in a blurred colour fringe this is a staircase that
// noise does not dither: |Cr| = 1 moves red by 1 level instead of 1.402,
// |Cb| = 1 moves blue by 2 instead of 1.772. It shrinks red's fringes and
// stretches blue's, the same way at every dot, and so biases the lateral
// colour the calibration measures (docs/validation.md, "Dispersion
// recovery"). UndoJpegColourRounding finds, per pixel, the integer
// (Y, Cb, Cr) that the decoder's fixed-point arithmetic maps to the 8-bit RGB
// it produced (the one nearest the exact inverse when several do) and
// recomputes RGB without the rounding. Pixels with no such triple (clipped,
// another decoder, not a JPEG) keep their values.
//
// ReadJpegExactColour avoids the question: it reads the file's quantised DCT
// coefficients (libjpeg's jpeg_read_coefficients), dequantises them with the
// file's own tables and inverse-transforms them in floating point
// (cv::idct: JPEG's DCT is the orthonormal 8 x 8 one), upsamples subsampled
// chroma as libjpeg's default ("fancy", triangular) upsampling does, and
// converts Y, Cb, Cr to RGB with the JFIF coefficients, nothing rounded. So
// the result depends neither on an RGB decoder's rounding nor on the 8-bit
// output of libjpeg's IDCT, which on a flat area (every AC coefficient
// quantised to zero: noise does not dither it) rounds each of Y, Cb and Cr
// once more, by up to half a level (blue: 1.772 x that through Cb).
// libjpeg is used by hand here, not through OpenImageIO (the project's image
// reader elsewhere), because OpenImageIO's JPEG reader returns RGB only.
//
// What the codec left uncertain in a flat area is then its quantisation
// alone: a block's mean is DC q / 8 (q the table's DC step), so the true
// mean lies anywhere within q / 8 levels, for Y and for each chroma plane
// (JpegQuantisation, FlatAreaLevelError: the calibration's JPEG budget term
// of the gains, from the file's own tables).
#pragma once
#include <opencv2/core.hpp>

#include <array>
#include <cstdint>
#include <string>
#include <vector>

namespace lgtsim::calibration {

struct JpegColourResult {
  cv::Mat linear;          // CV_32FC3 linear RGB
  double undone_fraction;  // of the pixels, those whose YCbCr was found
};

// `linear`: CV_32FC3 linear RGB decoded from 8-bit sRGB (every value within
// 0.02 of a code level, else the image is returned as it is with fraction 0).
JpegColourResult UndoJpegColourRounding(const cv::Mat& linear);

// The quantisation a JPEG was coded with, as its DQT tables say (libjpeg's
// JQUANT_TBL, natural order): the luma table's and the chroma tables' DC
// steps (the larger of Cb's and Cr's; 0 for a grey JPEG) and the chroma's
// subsampling (max sampling factor over chroma's: 2, 2 for 4:2:0).
struct JpegQuantisation {
  int luma_dc = 0, chroma_dc = 0;
  int chroma_subsampling_h = 1, chroma_subsampling_v = 1;
  bool grey = false;
};

struct JpegDecoded {
  cv::Mat linear;  // CV_32FC3 linear RGB
  JpegQuantisation quantisation;
};

// The rms error, in 8-bit levels of R, G and B, of a flat area's decoded
// mean from the DC quantisation alone: Y's and each chroma plane's block
// mean uniform over a step of q / 8 levels (rms q / (8 sqrt 12); noise under
// a step does not dither it, so no averaging over blocks removes it), carried
// through the JFIF matrix (R = Y + 1.402 Cr, G = Y - 0.344 Cb - 0.714 Cr,
// B = Y + 1.772 Cb) in quadrature.
std::array<double, 3> FlatAreaLevelError(const JpegQuantisation& q);

// The JPEG file `path` (or its bytes, `name` for messages) as CV_32FC3
// linear RGB, decoded from its coefficients in floating point as described
// above (R = Y + 1.402 (Cr - 128), G = Y - 0.344136 (Cb - 128) - 0.714136
// (Cr - 128), B = Y + 1.772 (Cb - 128), clamped to [0, 255], then
// sRGB-decoded), and its quantisation. A greyscale JPEG is read as grey.
// Throws lgtsim::Error naming the file for a missing, truncated or corrupt
// file, or a colour space other than YCbCr or grey (CMYK, Adobe RGB-coded).
JpegDecoded ReadJpegExactColour(const std::string& path);
JpegDecoded DecodeJpegExactColour(const std::vector<uint8_t>& bytes, const std::string& name);

}  // namespace lgtsim::calibration
