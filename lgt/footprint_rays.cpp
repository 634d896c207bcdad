// The footprint gather's rays and plane groups: for an eye, each pupil cell
// traced to a beam whose footprint on every depth plane is a box (offset and
// size in pixels, from the ray and its Jacobian across the cell) at the
// pyramid level that filters it; per plane the spread match that keeps a
// small blur from coming out too wide; and per beam its plane groups, runs
// of consecutive planes through which its footprint moves by less than the
// merge tolerance, which the beam sees as one plane (MakeFootprintRays).
#include <algorithm>
#include <array>
#include <cmath>
#include <tuple>
#include <utility>
#include <vector>

#include "core/error.h"
#include "lgt/footprint_gather.h"
#include "lgt/footprint_weights.h"

namespace lgtsim {

using footprint::AxisWeights;
using footprint::TentWeights;

int FootprintRays::max_level() const {
  int m = 0;
  for (const Footprint& f : footprint) m = std::max(m, f.level);
  return m;
}

int FootprintRays::reach_px() const {
  double m = 0;
  for (const Footprint& f : footprint) {
    // A tap's sample lies within a sample spacing (2^L) of the box's edge,
    // and a level-L sample's box reaches 2^(L-1) + 1/2 px beyond it.
    const double texel = f.level == 0 ? 1.0 : std::ldexp(1.5, f.level) + 0.5;
    m = std::max({m, std::abs(f.ox) + f.wx / 2 + texel, std::abs(f.oy) + f.wy / 2 + texel});
  }
  return static_cast<int>(std::ceil(m)) + 1;
}

namespace {

// The second moment of a level-0 footprint's weights about its offset x:
// the box's w^2 / 12 plus what the tent's interpolation adds, which for a
// point at a fraction f between samples is f (1 - f) (up to 1/4 px^2).
double TentSpread(double x, double w) {
  const AxisWeights a = TentWeights(x, w);
  double m2 = 0;
  for (int i = 0; i < 4; ++i) m2 += a.w[i] * (a.j0 + i - x) * (a.j0 + i - x);
  return m2;
}

// The interpolation's spread adds to the blur's, and the image's pixels are
// already box means of the scene, so a small blur came out too wide:
// against Mitsuba's thin lens a 0.54 px blur was further from the truth than
// no blur at all (tests/reference); on level L the samples' own boxes add
// theirs. On every plane the beams' offsets and widths are therefore scaled
// about their centroid, per axis, by the s in [0, 1] at which the beams'
// total second moment, interpolation and boxes included, equals the
// pupil's alone, sum w_r ((o_r - m)^2 + w_r^2 / 12). The cells still tile
// the (smaller) disc and every weight stays >= 0, so the disocclusion rule
// and the cost are unchanged; at large blurs s -> 1.
// Returns the centroid and s applied.
std::pair<double, double> MatchAxisSpread(FootprintRays& rays, int k, bool y_axis) {
  const int nr = rays.ray_count(), np = rays.plane_count;
  auto o = [&](int r) -> float& {
    Footprint& f = rays.footprint[size_t(r) * np + k];
    return y_axis ? f.oy : f.ox;
  };
  auto w = [&](int r) -> float& {
    Footprint& f = rays.footprint[size_t(r) * np + k];
    return y_axis ? f.wy : f.wx;
  };
  double mean = 0, target = 0;
  for (int r = 0; r < nr; ++r) mean += rays.weight[r] * o(r);
  for (int r = 0; r < nr; ++r)
    target += rays.weight[r] * ((o(r) - mean) * (o(r) - mean) + w(r) * w(r) / 12.0);
  // A beam's own spread: the interpolation's, and on level L (samples n =
  // 2^L px apart) the samples' n-px boxes, (n^2 - 1) / 12.
  const int level = rays.footprint[k].level;
  const double n = std::ldexp(1.0, level), box = (n * n - 1) / 12;
  auto own = [&](double x, double width) {
    return level == 0 ? TentSpread(x, width) : n * n * TentSpread((x + 0.5) / n, width / n) + box;
  };
  auto spread = [&](double s) {
    double m2 = 0;
    for (int r = 0; r < nr; ++r) {
      const double d = s * (o(r) - mean);
      m2 += rays.weight[r] * (d * d + own(mean + d, s * w(r)));
    }
    return m2;
  };
  if (spread(1) <= target) return {mean, 1.0};
  double lo = 0, hi = 1;  // spread(lo) <= target < spread(hi), when the centroid's own spread allows
  if (spread(0) > target) hi = 0;
  for (int it = 0; it < 40 && hi > 0; ++it) ((spread((lo + hi) / 2) <= target) ? lo : hi) = (lo + hi) / 2;
  const double s = hi > 0 ? (lo + hi) / 2 : 0;
  for (int r = 0; r < nr; ++r) {
    o(r) = float(mean + s * (o(r) - mean));
    w(r) = float(s * w(r));
  }
  return {mean, s};
}
void MatchSpread(FootprintRays& rays, int k) {
  CrossingScale& c = rays.crossing_scale[k];
  std::tie(c.centre_x, c.scale_x) = MatchAxisSpread(rays, k, false);
  std::tie(c.centre_y, c.scale_y) = MatchAxisSpread(rays, k, true);
}

// Ray r's plane groups: runs of consecutive planes of one merge tolerance
// (rays.merge_tolerance) over which every edge of its footprint box stays
// within it (the span of each edge's positions); the group's box has the
// middle of each edge's span.
void GroupPlanes(FootprintRays& rays, int r) {
  const int np = rays.plane_count;
  const Footprint* f = &rays.footprint[size_t(r) * np];
  const std::vector<double>& tol = rays.merge_tolerance;
  auto edges = [](const Footprint& b) {
    return std::array<double, 4>{b.ox - b.wx / 2.0, b.ox + b.wx / 2.0, b.oy - b.wy / 2.0, b.oy + b.wy / 2.0};
  };
  for (int k = 0; k < np;) {
    std::array<double, 4> lo = edges(f[k]), hi = lo;
    const double tolerance = tol.empty() ? 0 : tol[k];
    int last = k;
    while (tolerance > 0 && last + 1 < np && tol[last + 1] == tolerance) {
      const std::array<double, 4> e = edges(f[last + 1]);
      bool fits = true;
      for (int i = 0; i < 4; ++i) fits = fits && std::max(hi[i], e[i]) - std::min(lo[i], e[i]) <= tolerance;
      if (!fits) break;
      for (int i = 0; i < 4; ++i) {
        lo[i] = std::min(lo[i], e[i]);
        hi[i] = std::max(hi[i], e[i]);
      }
      ++last;
    }
    Footprint g = f[k];
    if (last > k) {
      double m[4];
      for (int i = 0; i < 4; ++i) m[i] = (lo[i] + hi[i]) / 2;
      g = {float((m[0] + m[1]) / 2), float((m[2] + m[3]) / 2), float(m[1] - m[0]), float(m[3] - m[2]),
           f[k].level};
    }
    rays.groups.push_back({k, last, g});
    k = last + 1;
  }
}

}  // namespace

FootprintRays MakeFootprintRays(const Eye& eye, int n, const DepthPlanes& planes, double focal_px,
                                double merge_px) {
  ValidateEye(eye);
  Require(focal_px > 0, "focal length must be positive");
  Require(std::isfinite(merge_px) && merge_px >= 0 && merge_px <= 8,
          "the plane merge tolerance must be 0 to 8 px");
  const std::vector<PupilCell> cells = PupilCells(n);
  // TraceEyeRays takes axis-frame points; the lattice is square in the display
  // frame, so rotate each cell centre by -phi first.
  const double phi = eye.refraction.axis_deg * M_PI / 180, c = std::cos(phi), s = std::sin(phi);
  auto to_axis = [&](double x, double y) { return std::make_pair(c * x + s * y, -s * x + c * y); };
  // Sphero-cylinder rays are linear in the pupil point, so the difference is
  // exact; with higher orders it is the local Jacobian (to O(kStep)).
  constexpr double kStep = 1e-3;
  FootprintRays out;
  out.radius_steps = n;
  out.plane_count = planes.count();
  out.merge_px = merge_px;
  for (const PupilCell& cell : cells) {
    const std::vector<PupilRay> r = TraceEyeRays(
        eye, {to_axis(cell.x, cell.y), to_axis(cell.x + kStep, cell.y), to_axis(cell.x, cell.y + kStep)});
    out.weight.push_back(float(cell.weight));
    for (int k = 0; k < planes.count(); ++k) {
      const double D = planes.diopters(k);
      auto offset = [&](const PupilRay& ray) {
        return std::array<double, 2>{focal_px * (ray.px * D + ray.sx), -focal_px * (ray.py * D + ray.sy)};
      };
      const auto o = offset(r[0]), ox = offset(r[1]), oy = offset(r[2]);
      // The cell's image is the parallelogram spanned by J (width, 0) and J (0, height);
      // the box spans its larger edge projection on each axis (exact when J is diagonal).
      const double wx =
          std::max(std::abs(ox[0] - o[0]) * cell.width, std::abs(oy[0] - o[0]) * cell.height) / kStep;
      const double wy =
          std::max(std::abs(ox[1] - o[1]) * cell.width, std::abs(oy[1] - o[1]) * cell.height) / kStep;
      Require(std::abs(o[0]) + wx < 30000 && std::abs(o[1]) + wy < 30000,
              "blur too large: a footprint reaches beyond 30000 px");
      out.footprint.push_back({float(o[0]), float(o[1]), float(wx), float(wy), 0});
    }
  }
  // One level per plane, from its widest footprint: level 0 below 2 px, above
  // that the level whose texels are 1/2 to 1 of it. A coarse texel moves a
  // point to the texel's centre, so the cells of one plane must share a level
  // or their footprints would no longer tile.
  const int nr = out.ray_count(), np = out.plane_count;
  out.crossing_scale.assign(np, CrossingScale{});
  for (int k = 0; k < np; ++k) {
    double w = 0;
    for (int r = 0; r < nr; ++r) {
      const Footprint& f = out.footprint[size_t(r) * np + k];
      w = std::max({w, double(f.wx), double(f.wy)});
    }
    const int level = w < 2 ? 0 : static_cast<int>(std::floor(std::log2(w)));
    for (int r = 0; r < nr; ++r) out.footprint[size_t(r) * np + k].level = level;
    // A plane in focus (its image within kInFocusPx of a point) is a group of
    // its own, so that it is the input itself whatever lies around it.
    double reach = 0;
    for (int r = 0; r < nr; ++r) {
      const Footprint& f = out.footprint[size_t(r) * np + k];
      reach = std::max({reach, std::abs(f.ox) + f.wx / 2.0, std::abs(f.oy) + f.wy / 2.0});
    }
    MatchSpread(out, k);
    // merge_px times the power of two at or below the widest footprint
    // (2^L on level L >= 1, finer on level 0), at least merge_px / 8: a
    // fixed fraction of the beams' size, so that a plane in focus is moved
    // by at most merge_px / 16 (docs/model-choices.md, 2026-12-22).
    if (merge_px > 0)
      out.merge_tolerance.push_back(
          2 * reach < kInFocusPx ? 0.0
                                 : std::ldexp(merge_px, w > 0.125 ? int(std::floor(std::log2(w))) : -3));
  }
  for (int r = 0; r < nr; ++r) {
    out.group_begin.push_back(static_cast<int>(out.groups.size()));
    GroupPlanes(out, r);
  }
  out.group_begin.push_back(static_cast<int>(out.groups.size()));
  return out;
}

}  // namespace lgtsim
