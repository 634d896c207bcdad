// The modelled lens capture (optics-model.md, "Lens captures"; paper section
// 5.2 and appendix A): what the paper's camera records of a chart at
// `distance_m` through an extra trial lens (S, C, phi) at vertex distance v,
// from a model independent of the tree's geometric rays.
//
// Steps, each a physical effect:
//  1. magnification about the optical axis (the image centre), appendix A
//     eq. 5 for the chart at `distance_m` per colour channel
//     (core/spectacle_lens.h: LensOpticsFor): M_c = 1 / (1 - v P_c (1 - v / d)) along phi (P = S) and
//     phi + 90 (P = S + C), P_c = P (mu_c - 1) / (mu_y - 1), so red is
//     magnified less and blue more than green (lateral colour; green's
//     mu_g = mu_y gives the nominal M); each channel is resampled bilinearly
//     with its own map (`lateral_colour` false, or `chromatic` false: every
//     channel at the nominal M).
//  2. blur, per colour channel: the wave PSF (validate/wave_psf.h) of the
//     camera pupil at the channel's wavelength (700 / 510 / 440 nm), with the
//     vergence error 1/focus - 1/distance + the lens's effective power
//     P_c M per meridian, P_c = P (mu_c - 1) / (mu_y - 1) (chromatic; off with
//     `chromatic` false). The defocus keeps the appendix's P_c M with the
//     nominal M (the exact P_c M_c differs by < 0.01 D for Table 2's lenses).
//  3. exposure: the chart's white (1.0) reaches `white_level` of the full
//     well, times the lens's transmission.
//  4. sensor noise: shot noise (Gaussian of variance = electrons, the Poisson
//     limit) and read noise, from a counter-based hash of (seed, pixel,
//     channel): reproducible and thread-independent.
//  5. linear -> sRGB, 8-bit quantisation, JPEG (cv::imencode, 4:2:0) at
//     `jpeg_quality`, decoded back. Its chroma coding moves the centroids of
//     channels misregistered by the lateral colour by up to ~0.4 px.
// The reference is the same camera without the lens (M = 1, no lens power,
// transmission 1) and an independent noise seed.
#pragma once
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include <array>
#include <cstdint>
#include <optional>
#include <vector>

#include "core/spectacle_lens.h"

namespace lgtsim {

// The paper's camera at ISO 100 (APS-C): see capture.h's steps.
struct CameraModel {
  double focal_px = 0;    // 0: take the chart's
  double pupil_mm = 4.0;  // f = 20 mm at f/5
  double focus_m = 7.0;
  std::array<double, 3> wavelength_nm = {700, 510, 440};
  double full_well_e = 20000;
  double read_noise_e = 3;
  double white_level = 0.8;    // the chart's white, fraction of full scale without the lens
  int jpeg_quality = 90;       // 0: no JPEG (CaptureResult::jpeg then holds a PNG), to isolate the codec
  bool chromatic = true;       // the lens's chromatic power
  bool lateral_colour = true;  // per-channel magnification M_c (only with `chromatic`)
  bool noise = true;
};

struct CaptureResult {
  cv::Mat image;            // CV_8UC3 sRGB RGB, as decoded from the JPEG
  std::vector<uchar> jpeg;  // the JPEG file's bytes
  nlohmann::json truth;     // lens, v, magnifications, powers, gain, noise settings, seed
};

// `chart` CV_32FC3 linear; `lens` empty = the reference (no lens).
CaptureResult CaptureChart(const cv::Mat& chart, double distance_m, const std::optional<TrialLens>& lens,
                           const CameraModel& camera, uint64_t seed);

// The wave PSFs used for one channel set (for inspection and tests).
std::array<cv::Mat, 3> CapturePsfs(double distance_m, const std::optional<TrialLens>& lens,
                                   const CameraModel& camera);

}  // namespace lgtsim
