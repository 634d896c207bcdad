// The eye's chromatic aberration in the renderer (`--lca`, core/chromatic_eye.h).
// The renderer treats the three colour channels alike, so each channel is
// rendered with its own eye (sphere + dS_c: three trees over the same plane
// stack) and the channels are merged. Used by `lgtsim render` and `psf`.
#pragma once
#include <CLI/CLI.hpp>
#include <opencv2/core.hpp>

#include <array>
#include <string>

#include "core/eye.h"
#include "core/pupil.h"
#include "core/scene.h"
#include "lgt/render.h"

namespace lgtsim::cli {

// Render(scene, ChannelEye(eye, c), settings) for c = R, G, B, channel c of
// each merged into one image. The result's tree or footprints, plane data and
// counts are green's; build and gather times are the sums of the three, the
// border band the widest.
// Adds --lca (off by default; docs/model-choices.md says why).
void AddLcaOption(CLI::App* app, bool& lca);
// Adds --diffraction (off by default; docs/model-choices.md says why).
void AddDiffractionOption(CLI::App* app, bool& diffraction);
// The channels' effective wavelengths in nm (R, G, B: the sRGB primaries'), for lgt/diffraction.h.
std::array<double, 3> ChannelWavelengthsNm();

// "lgtsim: --lca: ..." the channels' defocus and its source, one line.
std::string LcaMessage();

RenderResult RenderWithLca(const RgbdScene& scene, const Eye& eye, const RenderSettings& settings);

// The point spread per channel (RenderPointSpread with ChannelEye), merged
// into a CV_32FC3 image of one size (the largest channel's).
cv::Mat PointSpreadWithLca(const Eye& eye, const PupilGrid& grid, double diopters, double focal_px,
                           int size = 0);

}  // namespace lgtsim::cli
