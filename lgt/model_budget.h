// No more planes and rays than a scene needs (`--planes auto`, `--rays auto`),
// derived from the scene's dioptric range and the eye, not by trial.
//
// Planes. A pixel at dioptric distance D is drawn on its nearest plane D_k,
// |D - D_k| <= step / 2, so the diameter of its blur, f_px A |D - P| for the
// meridian power P, is off by at most f_px A step / 2 pixels. Choosing the
// step so that this error is at most `blur_error_px` (default 0.25 px) gives
//   NP = ceil((D_near - D_far) f_px A / (2 blur_error_px)) + 1,
// and a scene whose whole range moves the blur by less than that (an eye
// chart at one distance) gets one plane. Planes no pixel lies on are counted
// and reported (they cost only tree levels every ray passes).
//
// Rays. The pupil grid of radius n lattice steps lays its rays' cells
// blur / (2 n) pixels apart on a plane whose blur diameter is `blur`. Asking
// for at most `ray_spacing_px` (default 0.2 px) between neighbouring rays'
// cells at the largest blur in the scene (either meridian, any plane) gives
// n = ceil(blur_max / (2 ray_spacing_px)), and at least `min_grid_radius`
// (16); a blur under one spacing needs one ray (a pinhole). Why so many: each
// cell's weight is a count of lattice points, and a cell edge cuts the disc
// along a line the lattice does not follow, so a weight is off by up to a
// lattice column, a relative error of about h / blur that does not average
// out. Small blurs (a few cells) suffer most: at 1.9 px, n = 5 gave 34.5 dB
// on a high-contrast checkerboard and n = 4 gave 40.3 dB (the lattice beats
// against the pixel grid, non-monotonically); n >= 16 with h <= 0.2 px kept
// every case tried above 43 dB. The
// defaults are checked against the error budget (PSNR 40 dB, SSIM 0.99
// against 255 planes and a grid of at least 40 steps' radius) by
// tests/model_budget_test.cpp.
#pragma once
#include <opencv2/core.hpp>
#include <string>

#include "core/eye.h"

namespace lgtsim {

struct ModelBudget {
  double blur_error_px = 0.25;  // allowed blur-diameter error from depth discretisation
  double ray_spacing_px = 0.2;  // allowed spacing of neighbouring rays' cells at the largest blur
  int min_grid_radius = 16;     // at least this many lattice steps once the blur exceeds one spacing
};

struct ModelChoice {
  int planes = 1;
  int occupied_planes = 1;   // planes at least one pixel lies on
  int grid_radius = 0;       // n
  int rays = 1;              // lattice points in the disc of radius n
  double max_blur_px = 0;    // largest blur diameter over the scene, either meridian
  double range_blur_px = 0;  // how much the blur changes over the scene's dioptric range
};

// The fewest planes and rays that keep the image within the budget.
ModelChoice ChooseModel(const cv::Mat& depth_m, const Eye& eye, double focal_px,
                        const ModelBudget& budget = {});

}  // namespace lgtsim
