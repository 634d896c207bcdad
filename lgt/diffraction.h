// Diffraction by the eye's pupil (`--diffraction` in render and psf): the
// geometric image convolved with the in-focus Airy pattern of the pupil,
//   I(theta) = (2 J1(v) / v)^2,  v = pi A theta / lambda,
// A the pupil diameter, first zero at theta = 1.22 lambda / A, integrated
// over each pixel (one pixel = 1 / focal_px rad). The Airy pattern is the
// same at every depth, so convolving each plane's blur with it is convolving
// the image: at focus the PSF is the Airy pattern exactly, at large defocus
// the variances add as the wave PSF's do (docs/model-choices.md, "Diffraction",
// says what is left out: the ring structure of a slightly defocused PSF).
// Each colour channel takes its own wavelength. A point's spread (`psf`)
// combines blur and Airy pattern on a grid fine enough for the Airy core and
// integrates the sum over each pixel once, as a sensor does.
#pragma once
#include <opencv2/core.hpp>

#include <array>
#include <functional>

namespace lgtsim {

// The Airy pattern's first zero in pixels: 1.22 lambda / A * focal_px.
double AiryFirstZeroPx(double pupil_mm, double wavelength_nm, double focal_px);

// CV_32FC1, odd side 2 R + 1, summing to 1, the pattern integrated over each
// pixel by 9 x 9 samples (more when the first zero is under 2 px). R is 16
// first-zero radii (the rings beyond hold about 1 % of the energy), at least
// 2 px; throws beyond 1024 px.
cv::Mat AiryPattern(double pupil_mm, double wavelength_nm, double focal_px);

// `image` (CV_32FC1 or CV_32FC3) with channel c convolved with
// AiryPattern(pupil, wavelengths_nm[c], focal_px); beyond the edges as
// `border` (an OpenCV border: repeated for a scene, zero for a PSF); the
// DFT's rounding below zero is clipped to 0.
cv::Mat WithDiffraction(const cv::Mat& image, double pupil_mm, double focal_px,
                        const std::array<double, 3>& wavelengths_nm, int border = cv::BORDER_REPLICATE);

// A point spread image with diffraction: zero-padded to hold the widest
// channel's Airy pattern too, then convolved; `side` > 0 crops the centre to it.
// This is render's rule (the image convolved at its own pixels).
cv::Mat PointSpreadWithDiffraction(const cv::Mat& psf, double pupil_mm, double focal_px,
                                   const std::array<double, 3>& wavelengths_nm, int side = 0);

// The fine grid's factor for a point's spread: the least odd s that puts the
// shortest wavelength's first zero at >= 2 px of focal_px * s (1 when it is
// already), lowered (odd, >= 1) so the fine image of `side` px stays under
// 1024 px a side; 1 for a geometric blur `blur_px` of 8 px or more across,
// whose variance dwarfs the pixel's 1/12 px^2 (the fine grid would change its
// moment diameter by under 1 %, at up to s^2 the cost).
int AiryOversampling(double pupil_mm, double shortest_wavelength_nm, double focal_px, double blur_px,
                     int side);

// A point's spread with diffraction as a sensor records it: the point's
// geometric image, rendered by `geometric(focal_px * s, side * s)` (odd side;
// one channel per wavelength, or one for all three) with s =
// AiryOversampling, is convolved there with each channel's Airy pattern and
// each pixel sums its s x s cells. When both the blur and the Airy core are
// under a pixel, convolving their pixel images instead integrates over the
// pixel twice (and the footprint gather's sub-pixel spread not at all); the
// fine grid integrates once. Sides as PointSpreadWithDiffraction's; with
// `side` 0, `geometric(focal_px, 0)` gives the geometric image's side;
// `blur_px` the geometric blur's largest diameter at focal_px.
using GeometricPointSpread = std::function<cv::Mat(double focal_px, int side)>;
cv::Mat PointSpreadWithDiffraction(const GeometricPointSpread& geometric, double blur_px, double pupil_mm,
                                   double focal_px, const std::array<double, 3>& wavelengths_nm,
                                   int side = 0);

}  // namespace lgtsim
