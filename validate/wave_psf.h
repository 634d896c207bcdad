// The wave-optics point spread function of a camera (or eye) with defocus
// and astigmatism (optics-model.md, "Lens captures"):
//   PSF(theta) = |FFT{ P(x) exp(i 2 pi W(x) / lambda) }|^2,
// P the circular pupil of diameter A, W the wavefront error in metres. For a
// vergence error delta (diopters: the eye's power minus the object's dioptric
// distance) along the axis meridian and across it,
//   W(x', y') = -(delta_axis x'^2 + delta_across y'^2) / 2,
// x' along the axis phi (counter-clockwise, y up on screen). Its gradient is
// the geometric ray's angle, -delta * p: the same rays as the tree's eqs. 1-3,
// so at large defocus the wave PSF tends to the tree's disc or ellipse.
// Higher orders (the Eye's HigherOrderWavefront, core/zernike.h) subtract
// their W_hoa from W, as the rays' slopes subtract grad W_hoa. The image is
// oriented as the renderer's: a pixel sees the point where its backward ray
// lands, minus the ray's angle, i.e. |FFT|^2 reflected through the centre;
// the field is conjugated for that (nothing changes for an even W).
//
// Sampling: an FFT of N samples spaced dx on the pupil gives angles spaced
// lambda / (N dx). We want `k` samples per image pixel (1 / focal_px rad), so
// the pupil window is N dx = k lambda focal_px; k (odd, so a pixel centre is a
// sample) is the least that holds the pupil's autocorrelation, N dx >= 2 A
// (no aliasing of |.|^2). N is then chosen so the pupil spans >= 128 samples
// and the field holds twice the output window. The k x k fine samples are
// summed per pixel (the sensor integrates over its pixel) or, with
// integrate_pixel false, the pixel centres are sampled. The pupil's edge is
// anti-aliased (4 x 4 coverage). The result, in image coordinates (x right,
// y down, the point at the centre pixel), sums to 1.
#pragma once
#include <opencv2/core.hpp>

#include <memory>

#include "core/eye.h"

namespace lgtsim {

struct WavePsfSpec {
  double pupil_mm = 4.0;
  double wavelength_nm = 550.0;
  double defocus_axis_D = 0;    // vergence error along the axis meridian phi
  double defocus_across_D = 0;  // along phi + 90
  double axis_deg = 0;
  double focal_px = 1000;  // one pixel = 1 / focal_px rad
  int size = 0;            // odd side in pixels; 0 = WavePsfSize
  bool integrate_pixel = true;
  int oversample = 0;  // fine samples per pixel, odd; 0 = the least without aliasing
  std::shared_ptr<const HigherOrderWavefront> higher_order;  // stated over >= pupil_mm; null: none
};

// A side that holds the geometric blur (higher orders' largest slope
// included) plus four Airy radii (at least 4 px) each side.
int WavePsfSize(const WavePsfSpec& spec);
// CV_64FC1, odd side, sums to 1.
cv::Mat WavePointSpread(const WavePsfSpec& spec);

// First and second moments of a non-negative PSF image, pixels, image
// coordinates (x right, y down) about its centroid.
struct SpreadMoments {
  double mean_x = 0, mean_y = 0, xx = 0, yy = 0, xy = 0;
};
SpreadMoments MeasureMoments(const cv::Mat& psf);

}  // namespace lgtsim
