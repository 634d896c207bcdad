// The footprint gather's sampling along one axis, shared by the rays (their
// spread match, footprint_rays.cpp) and the kernels (their taps,
// footprint_kernels.cpp): a footprint [x - w/2, x + w/2] read from samples
// at the integers through a tent per sample. Private to lgt/.
#pragma once
#include <cmath>

namespace lgtsim::footprint {

// Weights along one axis of the footprint [x - w/2, x + w/2] over the
// samples it touches, normalised to sum 1. At level 0 (w < 2) the image between
// pixel centres (at integers) is the linear interpolation of its samples (a
// tent per sample): an in-focus footprint (w = 0 at an integer) is the pixel
// itself, and any sub-pixel offset or width blends neighbours. At levels
// L >= 1 (footprints 1 to 2 texels wide) the samples are the texels' means,
// at their centres, read the same way.
struct AxisWeights {
  int j0;
  float w[4];  // samples j0 .. j0 + 3 (a footprint under 2 samples wide touches at most 4)
};
// Integral of the unit tent from -inf to d.
inline double TentCdf(double d) {
  if (d <= -1) return 0;
  if (d <= 0) return 0.5 * (d + 1) * (d + 1);
  if (d < 1) return 1 - 0.5 * (1 - d) * (1 - d);
  return 1;
}
inline AxisWeights TentWeights(double x, double w) {
  AxisWeights a{int(std::floor(x - w / 2)), {0, 0, 0, 0}};
  if (w < 1e-6) {  // a point: linear interpolation
    const double f = x - a.j0;
    a.w[0] = float(1 - f);
    a.w[1] = float(f);
    return a;
  }
  const double lo = x - w / 2, hi = x + w / 2;
  for (int i = 0; i < 4; ++i) a.w[i] = float((TentCdf(hi - (a.j0 + i)) - TentCdf(lo - (a.j0 + i))) / w);
  return a;
}

}  // namespace lgtsim::footprint
