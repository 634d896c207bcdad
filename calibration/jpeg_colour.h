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
// ReadJpegExactColour avoids the question: it decodes the file's Y, Cb, Cr
// directly (libjpeg's YCbCr output, JCS_YCbCr) and converts them to RGB in
// floating point with the JFIF coefficients, so the result does not depend
// on which RGB decoder (or which rounding) would otherwise have been used.
// libjpeg is used by hand here, not through OpenImageIO (the project's image
// reader elsewhere), because OpenImageIO's JPEG reader returns RGB only.
#pragma once
#include <opencv2/core.hpp>

#include <string>

namespace lgtsim::calibration {

struct JpegColourResult {
  cv::Mat linear;          // CV_32FC3 linear RGB
  double undone_fraction;  // of the pixels, those whose YCbCr was found
};

// `linear`: CV_32FC3 linear RGB decoded from 8-bit sRGB (every value within
// 0.02 of a code level, else the image is returned as it is with fraction 0).
JpegColourResult UndoJpegColourRounding(const cv::Mat& linear);

// The JPEG file `path` as CV_32FC3 linear RGB, from its decoded YCbCr
// (libjpeg's default upsampling and IDCT), R = Y + 1.402 (Cr - 128),
// G = Y - 0.344136 (Cb - 128) - 0.714136 (Cr - 128), B = Y + 1.772 (Cb - 128)
// without rounding, clamped to [0, 255], then sRGB-decoded. A greyscale JPEG
// is read as grey. Throws lgtsim::Error naming the file for a missing,
// truncated or corrupt file, or a colour space other than YCbCr or grey
// (CMYK, Adobe RGB-coded).
cv::Mat ReadJpegExactColour(const std::string& path);

}  // namespace lgtsim::calibration
