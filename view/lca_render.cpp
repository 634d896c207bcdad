#include "view/lca_render.h"

#include <algorithm>
#include <cstdio>
#include <vector>

#include "core/chromatic_eye.h"
#include "lgt/point_spread.h"

namespace lgtsim {

std::array<double, 3> ChannelWavelengthsNm() {
  return {kSrgbEffectiveWavelengthUm[0] * 1e3, kSrgbEffectiveWavelengthUm[1] * 1e3,
          kSrgbEffectiveWavelengthUm[2] * 1e3};
}

std::string LcaMessage() {
  const auto d = ChannelChromaticDefocus();
  char buf[300];
  std::snprintf(
      buf, sizeof buf,
      "lgtsim: --lca: the eye's chromatic defocus R %+.3f D, G %+.3f D, B %+.3f D (Thibos et al. 1992 at "
      "611/549/464 nm, refraction at 555 nm)\n",
      d[0], d[1], d[2]);
  return buf;
}

RenderResult RenderWithLca(const Eye& eye, const std::function<RenderResult(const Eye&)>& render) {
  std::vector<cv::Mat> channels(3);
  RenderResult green;
  double build_ms = 0, gather_ms = 0;
  int border_band_px = 0;
  for (int c = 0; c < 3; ++c) {
    RenderResult r = render(ChannelEye(eye, c));
    cv::extractChannel(r.image, channels[c], c);
    build_ms += r.build_ms;
    gather_ms += r.gather_ms;
    border_band_px = std::max(border_band_px, r.border_band_px);
    if (c == 1) green = std::move(r);
  }
  cv::merge(channels, green.image);
  green.build_ms = build_ms;
  green.gather_ms = gather_ms;
  green.border_band_px = border_band_px;
  return green;
}

cv::Mat PointSpreadWithLca(const Eye& eye, const PupilGrid& grid, double D, double focal_px, int size) {
  if (size == 0)
    for (int c = 0; c < 3; ++c) size = std::max(size, PointSpreadSize(ChannelEye(eye, c), D, focal_px));
  std::vector<cv::Mat> channels(3);
  for (int c = 0; c < 3; ++c) channels[c] = RenderPointSpread(ChannelEye(eye, c), grid, D, focal_px, size);
  cv::Mat psf;
  cv::merge(channels, psf);
  return psf;
}

}  // namespace lgtsim
