// The eye's chromatic aberration and diffraction as the renderer applies them
// (`--lca`, `--diffraction`; core/chromatic_eye.h, lgt/diffraction.h). The
// gathers treat the three colour channels alike, so with LCA each channel is
// rendered with its own eye (sphere + dS_c: three ray sets over one plane
// stack) and the channels merged; diffraction convolves each channel with
// the Airy pattern at its primary's wavelength.
#pragma once
#include <opencv2/core.hpp>

#include <array>
#include <functional>
#include <string>

#include "core/eye.h"
#include "core/pupil.h"
#include "lgt/render.h"

namespace lgtsim {

// The channels' effective wavelengths in nm (R, G, B: the sRGB primaries'), for lgt/diffraction.h.
std::array<double, 3> ChannelWavelengthsNm();

// "lgtsim: --lca: ..." the channels' defocus and its source, one line.
std::string LcaMessage();

// render(ChannelEye(eye, c)) for c = R, G, B, channel c of each merged into
// one image. The result's tree or footprints, plane data and counts are
// green's; build and gather times are the sums of the three, the border band
// the widest. `render` is lgt/render.h's Render over one scene and settings,
// or a Renderer's (the same images bit for bit).
RenderResult RenderWithLca(const Eye& eye, const std::function<RenderResult(const Eye&)>& render);

// The point spread per channel (RenderPointSpread with ChannelEye), merged
// into a CV_32FC3 image of one size (the largest channel's).
cv::Mat PointSpreadWithLca(const Eye& eye, const PupilGrid& grid, double diopters, double focal_px,
                           int size = 0);

}  // namespace lgtsim
