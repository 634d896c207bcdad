// The footprint gather's pupil lattice: the square lattice of cells (pitch
// 1/n of the pupil radius, display frame) clipped to the unit disc, each
// cell one beam weighted by its area inside the disc (PupilCells), and the
// lattice radius the gather takes at a given blur (ChooseLattice: cells at
// most 2 px apart, capped, which bounds the cost at large blur).
#include <algorithm>
#include <cmath>
#include <vector>

#include "core/error.h"
#include "lgt/footprint_gather.h"

namespace lgtsim {

namespace {

// Area (fraction of the cell) and centroid of the part of the cell
// [x0, x0 + h] x [y0, y0 + h] inside the unit disc, by a 64 x 64 midpoint
// rule (cells the rim does not cut are exact; a rim cell's area is then good
// to about 1e-3 of the cell, well under the rim's own staircase error).
struct CellPart {
  double area, cx, cy, ex, ey;  // area fraction, centre and size of the inside part's bounding box
};
CellPart InsideDisc(double x0, double y0, double h) {
  constexpr int kSub = 64;
  int inside = 0, i0 = kSub, i1 = -1, j0 = kSub, j1 = -1;
  for (int j = 0; j < kSub; ++j)
    for (int i = 0; i < kSub; ++i) {
      const double x = x0 + (i + 0.5) * h / kSub, y = y0 + (j + 0.5) * h / kSub;
      if (x * x + y * y > 1.0) continue;
      ++inside;
      i0 = std::min(i0, i);
      i1 = std::max(i1, i);
      j0 = std::min(j0, j);
      j1 = std::max(j1, j);
    }
  if (inside == 0) return {0, 0, 0, 0, 0};
  const double step = h / kSub;
  return {double(inside) / (kSub * kSub), x0 + (i0 + i1 + 1) * step / 2, y0 + (j0 + j1 + 1) * step / 2,
          (i1 - i0 + 1) * step, (j1 - j0 + 1) * step};
}

}  // namespace

std::vector<PupilCell> PupilCells(int n) {
  Require(n >= 1 && n <= 64, "the pupil lattice radius must be 1 to 64 steps, got " + std::to_string(n));
  const double h = 1.0 / n;
  std::vector<PupilCell> cells;
  double total = 0;
  for (int j = -n; j <= n; ++j)
    for (int i = -n; i <= n; ++i) {
      const CellPart part = InsideDisc((i - 0.5) * h, (j - 0.5) * h, h);
      if (part.area <= 0) continue;
      // A rim cell's beam covers the bounding box of its part inside the pupil.
      cells.push_back({part.cx, part.cy, part.ex, part.ey, part.area});
      total += part.area;
    }
  for (PupilCell& c : cells) c.weight /= total;
  return cells;
}

int ChooseLattice(double max_blur_px, double spacing_px, int min_radius, int max_radius) {
  Require(std::isfinite(max_blur_px) && max_blur_px >= 0, "the largest blur must be finite and >= 0");
  Require(spacing_px > 0 && min_radius >= 1 && max_radius >= min_radius,
          "bad lattice spacing or radius range");
  const double n = std::ceil(max_blur_px / (2 * spacing_px));
  return static_cast<int>(std::clamp(n, double(min_radius), double(max_radius)));
}

}  // namespace lgtsim
