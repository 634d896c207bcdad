#include "lgt/footprint_gather.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <tuple>
#include <utility>

#include "core/error.h"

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

int FootprintRays::max_level() const {
  int m = 0;
  for (const Footprint& f : footprint) m = std::max(m, f.level);
  return m;
}

int FootprintRays::reach_px() const {
  double m = 0;
  for (const Footprint& f : footprint) {
    const double texel = std::ldexp(1.0, f.level);
    m = std::max({m, std::abs(f.ox) + f.wx / 2 + texel, std::abs(f.oy) + f.wy / 2 + texel});
  }
  return static_cast<int>(std::ceil(m)) + 1;
}

namespace {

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

void MatchLevelZeroSpread(FootprintRays& rays, int k);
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
    if (level == 0) MatchLevelZeroSpread(out, k);
    // merge_px times the power of two at or below the widest footprint
    // (2^L on level L >= 1, finer on level 0), at least merge_px / 8: a
    // fixed fraction of the beams' size, so that a plane in focus is moved
    // by at most merge_px / 16 (docs/model-choices.md, 2026-12-22).
    if (merge_px > 0)
      out.merge_tolerance.push_back(std::ldexp(merge_px, w > 0.125 ? int(std::floor(std::log2(w))) : -3));
  }
  for (int r = 0; r < nr; ++r) {
    out.group_begin.push_back(static_cast<int>(out.groups.size()));
    GroupPlanes(out, r);
  }
  out.group_begin.push_back(static_cast<int>(out.groups.size()));
  return out;
}

namespace {

// Pyramid levels are planar: `channels` rows of `width` floats side by side
// in each row of a CV_32FC1 Mat, with kRowSlack floats to spare at the end,
// so that a kernel can load a whole vector from any texel of a row.
constexpr int kRowSlack = 16;
cv::Mat PlanarLevel(int rows, int width, int channels) {
  return cv::Mat(rows, channels * width + kRowSlack, CV_32FC1, cv::Scalar(0));
}

// 2 x 2 box means of a planar level `width` texels wide, the last
// row/column repeated when a side is odd.
cv::Mat HalveBox(const cv::Mat& in, int width, int channels) {
  const int W = (width + 1) / 2, H = (in.rows + 1) / 2;
  cv::Mat out = PlanarLevel(H, W, channels);
  tbb::parallel_for(0, H, [&](int y) {
    const float* r0 = in.ptr<float>(std::min(2 * y, in.rows - 1));
    const float* r1 = in.ptr<float>(std::min(2 * y + 1, in.rows - 1));
    float* o = out.ptr<float>(y);
    for (int c = 0; c < channels; ++c)
      for (int x = 0; x < W; ++x) {
        const int x0 = c * width + 2 * x, x1 = c * width + std::min(2 * x + 1, width - 1);
        o[c * W + x] = 0.25f * (r0[x0] + r0[x1] + r1[x0] + r1[x1]);
      }
  });
  return out;
}

// Level 1 of the colour (CV_32FC3, interleaved) as a planar level.
cv::Mat ColorLevel1(const cv::Mat& color) {
  const int W = (color.cols + 1) / 2, H = (color.rows + 1) / 2;
  cv::Mat out = PlanarLevel(H, W, 3);
  tbb::parallel_for(0, H, [&](int y) {
    const float* r0 = color.ptr<float>(std::min(2 * y, color.rows - 1));
    const float* r1 = color.ptr<float>(std::min(2 * y + 1, color.rows - 1));
    float* o = out.ptr<float>(y);
    for (int x = 0; x < W; ++x) {
      const int x0 = 3 * 2 * x, x1 = 3 * std::min(2 * x + 1, color.cols - 1);
      for (int c = 0; c < 3; ++c) o[c * W + x] = 0.25f * (r0[x0 + c] + r0[x1 + c] + r1[x0 + c] + r1[x1 + c]);
    }
  });
  return out;
}

// Level 1 of plane k: the 2 x 2 means of [P <= k] and I [P <= k] (planar:
// Q, then S r g b), taken straight from the pixels (the sums HalveBox would
// add, in its order, the last row/column repeated when a side is odd),
// without a full-size copy.
cv::Mat PlaneLevel1(const cv::Mat& color, const cv::Mat& index, int k) {
  const int W = (color.cols + 1) / 2, H = (color.rows + 1) / 2;
  cv::Mat out = PlanarLevel(H, W, 4);
  tbb::parallel_for(0, H, [&](int y) {
    const int ya = std::min(2 * y, color.rows - 1), yb = std::min(2 * y + 1, color.rows - 1);
    const uint8_t* p0 = index.ptr<uint8_t>(ya);
    const uint8_t* p1 = index.ptr<uint8_t>(yb);
    const float* c0 = color.ptr<float>(ya);
    const float* c1 = color.ptr<float>(yb);
    float* o = out.ptr<float>(y);
    for (int x = 0; x < W; ++x) {
      const int xa = 2 * x, xb = std::min(2 * x + 1, color.cols - 1);
      const float i00 = p0[xa] <= k ? 1.f : 0.f, i01 = p0[xb] <= k ? 1.f : 0.f;
      const float i10 = p1[xa] <= k ? 1.f : 0.f, i11 = p1[xb] <= k ? 1.f : 0.f;
      o[x] = 0.25f * (i00 + i01 + i10 + i11);
      for (int c = 0; c < 3; ++c)
        o[(1 + c) * W + x] = 0.25f * (i00 * c0[3 * xa + c] + i01 * c0[3 * xb + c] + i10 * c1[3 * xa + c] +
                                      i11 * c1[3 * xb + c]);
    }
  });
  return out;
}

}  // namespace

PlanePyramid::PlanePyramid(const cv::Mat& color, const PlaneStack& stack, int levels, int pad,
                           BorderRule border, const PyramidPlanes& wanted)
    : plane_count_(stack.count()), pad_(pad), border_(border), size_(color.size()) {
  const cv::Mat& plane_index = stack.index;
  const int plane_count = stack.count();
  Require(color.type() == CV_32FC3 && plane_index.type() == CV_8UC1 && color.size() == plane_index.size(),
          "the pyramid needs float RGB and a plane map of one size");
  Require(levels >= 0 && levels <= 16, "pyramid levels must be 0 to 16");
  Require(plane_count >= 1 && plane_count <= 255, "the plane count must be 1 to 255");
  Require(pad >= 0 && pad <= 1 << 15, "the border pad must be 0 to 32768 px");
  Require(wanted.empty() || int(wanted.size()) == levels, "the wanted pyramid planes must list every level");
  const int mode = border == BorderRule::kClamp ? cv::BORDER_REPLICATE : cv::BORDER_REFLECT;
  cv::Mat padded_color;
  cv::copyMakeBorder(color, padded_color, pad, pad, pad, pad, mode);
  cv::copyMakeBorder(plane_index, index_, pad, pad, pad, pad, mode);
  index_.convertTo(plane_map_, CV_32FC1);
  cv::split(padded_color, channels_);
  planes_.assign(levels, std::vector<cv::Mat>(plane_count - 1));
  if (levels == 0) return;
  widths_.push_back((padded_color.cols + 1) / 2);
  for (int L = 2; L <= levels; ++L) widths_.push_back((widths_.back() + 1) / 2);
  color_.push_back(ColorLevel1(padded_color));
  for (int L = 2; L <= levels; ++L) color_.push_back(HalveBox(color_.back(), widths_[L - 2], 3));
  auto want = [&](int L, int k) {
    return wanted.empty() || (k < int(wanted[L - 1].size()) && wanted[L - 1][k]);
  };
  // Plane by plane: level 1 from the pixels, each further level from the one
  // below, kept where wanted.
  tbb::parallel_for(0, plane_count - 1, [&](int k) {
    int top = 0;
    for (int L = 1; L <= levels; ++L)
      if (want(L, k)) top = L;
    cv::Mat level;
    for (int L = 1; L <= top; ++L) {
      level = L == 1 ? PlaneLevel1(padded_color, index_, k) : HalveBox(level, widths_[L - 2], 4);
      if (want(L, k)) planes_[L - 1][k] = level;
    }
  });
}

bool PlanePyramid::Covers(const PyramidPlanes& wanted) const {
  if (int(wanted.size()) > levels()) return false;
  for (size_t L = 0; L < wanted.size(); ++L)
    for (size_t k = 0; k < wanted[L].size(); ++k)
      if (wanted[L][k] && !has(int(L) + 1, int(k))) return false;
  return true;
}

PyramidPlanes PlanePyramid::built() const {
  PyramidPlanes b(levels(), std::vector<bool>(std::max(0, plane_count_ - 1)));
  for (int L = 1; L <= levels(); ++L)
    for (int k = 0; k + 1 < plane_count_; ++k) b[L - 1][k] = has(L, k);
  return b;
}

namespace {

// Weights along one axis of the footprint [x - w/2, x + w/2] over the
// samples it touches, normalised to sum 1. At level 0 (w < 2) the image between
// pixel centres (at integers) is the linear interpolation of its samples (a
// tent per sample): an in-focus footprint (w = 0 at an integer) is the pixel
// itself, and any sub-pixel offset or width blends neighbours. At levels
// L >= 1 (footprints 1 to 2 texels wide) a texel is a 2^L box (texel j
// covering [j, j + 1) in texel units), which adds little smear.
struct AxisWeights {
  int j0;
  float w[4];  // samples j0 .. j0 + 3 (a footprint under 2 samples wide touches at most 4)
};
// Integral of the unit tent from -inf to d.
double TentCdf(double d) {
  if (d <= -1) return 0;
  if (d <= 0) return 0.5 * (d + 1) * (d + 1);
  if (d < 1) return 1 - 0.5 * (1 - d) * (1 - d);
  return 1;
}
AxisWeights TentWeights(double x, double w) {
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
// no blur at all (tests/reference). On a level-0 plane the beams' offsets
// and widths are therefore scaled about their centroid, per axis, by the s
// in [0, 1] at which the beams' total second moment, interpolation
// included, equals the pupil's alone, sum w_r ((o_r - m)^2 + w_r^2 / 12).
// The cells still tile the (smaller) disc and every weight stays >= 0, so
// the disocclusion rule and the cost are unchanged; at large blurs s -> 1.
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
  auto spread = [&](double s) {
    double m2 = 0;
    for (int r = 0; r < nr; ++r) {
      const double d = s * (o(r) - mean);
      m2 += rays.weight[r] * (d * d + TentSpread(mean + d, s * w(r)));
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
void MatchLevelZeroSpread(FootprintRays& rays, int k) {
  CrossingScale& c = rays.crossing_scale[k];
  std::tie(c.centre_x, c.scale_x) = MatchAxisSpread(rays, k, false);
  std::tie(c.centre_y, c.scale_y) = MatchAxisSpread(rays, k, true);
}

// w in [1, 2) texels here, so at most 3 texels.
AxisWeights BoxWeights(double u, double w) {
  const double lo = u - w / 2, hi = u + w / 2;
  AxisWeights a{int(std::floor(lo)), {0, 0, 0, 0}};
  for (int i = 0; i < 4; ++i) {
    const double a0 = std::max(lo, double(a.j0 + i)), a1 = std::min(hi, double(a.j0 + i + 1));
    a.w[i] = a1 > a0 ? float((a1 - a0) / w) : 0.f;
  }
  return a;
}

// One beam's step on one plane, precomputed for every pixel. Level 0: the
// weights are the same for every pixel (the offset's fractional part is);
// level L: they depend on the pixel's phase (padded coordinate mod 2^L).
constexpr int kLanes = 16;

// At level L >= 1 the kLanes pixels of a packet share texels: for a packet
// whose first pixel has phase p, lane l's weight for the packet's q-th texel
// (from the first lane's first one, `first[p]`) is lanes[p][q * kLanes + l].
struct PacketWeights {
  std::vector<int> first, texels;
  std::vector<std::vector<float>> lanes;
};

// A level-0 step's nonzero taps: each tap's weight and its offset in the
// padded level-0 images (row-major, `stride` floats a row) from the pixel,
// in the order every level-0 sum takes them (rows, then columns).
struct BaseTap {
  float w;
  int offset;
};
struct BaseTaps {
  int n = 0;
  BaseTap tap[16];
};
BaseTaps TapsOf(const AxisWeights& ax, const AxisWeights& ay, int stride) {
  BaseTaps t;
  for (int j = 0; j < 4; ++j) {
    if (ay.w[j] == 0) continue;
    for (int i = 0; i < 4; ++i) {
      const float w = ax.w[i] * ay.w[j];
      if (w != 0) t.tap[t.n++] = {w, (ay.j0 + j) * stride + ax.j0 + i};
    }
  }
  return t;
}

// Level L >= 1, one slice of a packet's lanes (all 16, or 8 from lane 0 or
// 8): lane l's texel for weight slot i is base + index[l] + i (from the
// packet's first texel, x0 >> L) and its weight w[i][l].
struct SliceWeights {
  int base, slots;
  int32_t index[kLanes];
  float w[4][kLanes];
};

struct Step {
  int first, last;  // the planes of the beam's group
  int level;
  std::vector<AxisWeights> x, y;  // level 0: one each; level L: 2^L phases
  PacketWeights packet;           // level L >= 1
  std::vector<std::array<SliceWeights, 3>>
      slices;     // level L >= 1, per packet phase: 16 lanes, 8 from 0, 8 from 8
  BaseTaps taps;  // level 0
};

SliceWeights MakeSliceWeights(const std::vector<AxisWeights>& x, int level, int p, int h, int lanes) {
  const int mask = (1 << level) - 1;
  auto rel = [&](int l) { return ((p + h + l) >> level) + x[(p + h + l) & mask].j0; };
  SliceWeights sw{1 << 30, 0, {}, {}};
  for (int l = 0; l < lanes; ++l) sw.base = std::min(sw.base, rel(l));
  for (int l = 0; l < lanes; ++l) {
    sw.index[l] = rel(l) - sw.base;
    for (int i = 0; i < 4; ++i) {
      sw.w[i][l] = x[(p + h + l) & mask].w[i];
      if (sw.w[i][l] != 0) sw.slots = std::max(sw.slots, i + 1);
    }
  }
  return sw;
}

PacketWeights MakePacketWeights(const std::vector<AxisWeights>& x, int level) {
  const int n = 1 << level;
  PacketWeights pw;
  for (int p = 0; p < n; ++p) {
    int lo = 1 << 30, hi = -(1 << 30);
    auto rel = [&](int l) { return ((p + l) >> level) + x[(p + l) & (n - 1)].j0; };
    for (int l = 0; l < kLanes; ++l) {
      lo = std::min(lo, rel(l));
      hi = std::max(hi, rel(l) + 3);
    }
    std::vector<float> w(size_t(hi - lo + 1) * kLanes, 0.f);
    for (int l = 0; l < kLanes; ++l)
      for (int i = 0; i < 4; ++i) w[size_t(rel(l) - lo + i) * kLanes + l] = x[(p + l) & (n - 1)].w[i];
    pw.first.push_back(lo);
    pw.texels.push_back(hi - lo + 1);
    pw.lanes.push_back(std::move(w));
  }
  return pw;
}

Step MakeStep(const FootprintGroup& group, int stride) {
  const Footprint& f = group.footprint;
  Step s{group.first, group.last, f.level, {}, {}, {}, {}, {}};
  if (f.level == 0) {
    s.x.push_back(TentWeights(f.ox, f.wx));
    s.y.push_back(TentWeights(f.oy, f.wy));
    s.taps = TapsOf(s.x[0], s.y[0], stride);
    return s;
  }
  const int n = 1 << f.level;
  for (int phase = 0; phase < n; ++phase) {
    s.x.push_back(BoxWeights((phase + f.ox + 0.5) / n, f.wx / n));
    s.y.push_back(BoxWeights((phase + f.oy + 0.5) / n, f.wy / n));
  }
  s.packet = MakePacketWeights(s.x, f.level);
  for (int p = 0; p < n; ++p)
    s.slices.push_back({MakeSliceWeights(s.x, f.level, p, 0, kLanes),
                        MakeSliceWeights(s.x, f.level, p, 0, kLanes / 2),
                        MakeSliceWeights(s.x, f.level, p, kLanes / 2, kLanes / 2)});
  return s;
}

// The packet kernel is written once, with GCC's vector extensions (one lane
// per pixel), and compiled twice: for the build's target and, where the CPU
// has it, for AVX-512. Every lane gets the same IEEE operations in the same
// order (no FMA contraction) whatever the vector width, so the two give
// bit-identical images. Hand-written because the gather's sums are specific
// to this model (no library kernel computes them).
#define LGTSIM_INLINE inline __attribute__((always_inline))
// W lanes of a packet: W = 16 with AVX-512, else 8 (one AVX2 register; a
// packet is then two slices, so that each slice's accumulators stay in
// registers).
template <int W>
struct Lanes;
template <>
struct Lanes<8> {
  typedef float F __attribute__((vector_size(32)));
  typedef int32_t I __attribute__((vector_size(32)));
};
template <>
struct Lanes<16> {
  typedef float F __attribute__((vector_size(64)));
  typedef int32_t I __attribute__((vector_size(64)));
};
template <int W>
struct Slice {
  using F = typename Lanes<W>::F;
  using I = typename Lanes<W>::I;
  static LGTSIM_INLINE F Load(const float* p) {
    F v;
    std::memcpy(&v, p, sizeof v);
    return v;
  }
  static LGTSIM_INLINE F Select(I mask, F v) { return (F)(mask & (I)v); }  // v where mask, else +0
  static LGTSIM_INLINE bool Any(I mask) {
    for (int l = 0; l < W; ++l)
      if (mask[l]) return true;
    return false;
  }
  // What the slice's footprints see on one plane group.
  struct Seen {
    F a, n, c[3], f[3];
  };
};

struct WholeBeams;
struct GatherContext {
  const FootprintRays& rays;
  const PlanePyramid& pyramid;
  const std::vector<Step>& steps;        // like rays.groups
  const std::vector<WholeBeams>& whole;  // [k0 * plane_count + k1], built for the pairs in the window
  const cv::Mat& first_plane;            // CV_8UC1, unpadded: the nearest plane within reach of each pixel
  const cv::Mat& last_plane;             // CV_8UC1, unpadded: the farthest
  const float* plane;  // the padded level-0 plane map (as floats) and colour channels, continuous
  const float* channel[3];
};

// Level 0, the slice of W lanes from `pixel` (the offset of its first lane
// in the padded level-0 images). A tap hits when its plane is in the group,
// is nearer when before it. `before`: planes nearer than the group's first
// lie within the packet's reach (else no tap is nearer); `beyond`: planes
// farther than its last do (else every tap at or after its first hits), so
// the plane map is read and compared only where the answer is not known.
template <int W, bool before, bool beyond>
LGTSIM_INLINE void SeeBaseTaps(const GatherContext& g, const Step& st, int pixel,
                               typename Slice<W>::Seen& s) {
  using V = Slice<W>;
  using F = typename V::F;
  const F first = F{} + float(st.first), last = F{} + float(st.last);
  for (int t = 0; t < st.taps.n; ++t) {
    const BaseTap tap = st.taps.tap[t];
    const int at = pixel + tap.offset;
    const F wv = F{} + tap.w;
    F hit = wv;
    if constexpr (before || beyond) {
      const F p = V::Load(g.plane + at);
      if constexpr (before && beyond) hit = V::Select((p >= first) & (p <= last), wv);
      if constexpr (before && !beyond) hit = V::Select(p >= first, wv);
      if constexpr (!before && beyond) hit = V::Select(p <= last, wv);
      if constexpr (before) s.n += V::Select(p < first, wv);
    }
    s.a += hit;
    for (int ch = 0; ch < 3; ++ch) {
      const F v = V::Load(g.channel[ch] + at);
      s.c[ch] += hit * v;
      s.f[ch] += wv * v;
    }
  }
}
template <int W>
LGTSIM_INLINE void SeeBase(const GatherContext& g, const Step& st, int k0, int k1, int pixel,
                           typename Slice<W>::Seen& s) {
  const bool before = st.first > k0, beyond = st.last < k1;
  if (before && beyond)
    SeeBaseTaps<W, true, true>(g, st, pixel, s);
  else if (before)
    SeeBaseTaps<W, true, false>(g, st, pixel, s);
  else if (beyond)
    SeeBaseTaps<W, false, true>(g, st, pixel, s);
  else
    SeeBaseTaps<W, false, false>(g, st, pixel, s);
}

// Level L >= 1: for each of the slice's lanes and each weight slot, the
// texel is fetched by one vector load and a permutation (the level is
// planar), from the cumulative means up to the group's last plane (1 and the
// mean colour for the farthest plane) and up to the plane before its first
// (0 for the nearest). The packet's texels lie within its reach, planes
// k0 .. k1: when the group's last plane is at or beyond k1, the means up to
// it are exactly 1 and the mean colour (the same sums of the same pixels),
// and when its first is at or before k0, those before it are exactly 0, so
// that part of the pyramid need not be read. A = Q_last - Q_before, N =
// Q_before, C = S_last - S_before, F the mean colour.
template <int W>
LGTSIM_INLINE void SeeLevel(const PlanePyramid& pyr, const Step& st, int k0, int k1, int x0, int y0, int h,
                            typename Slice<W>::Seen& s) {
  using V = Slice<W>;
  using F = typename V::F;
  static_assert(W == kLanes || W == kLanes / 2);
  const int L = st.level, mask = (1 << L) - 1, width = pyr.width(L);
  const SliceWeights& sw = st.slices[x0 & mask][W == kLanes ? 0 : 1 + h / W];
  const AxisWeights& ay = st.y[y0 & mask];
  const int ty = (y0 >> L) + ay.j0, tx = (x0 >> L) + sw.base;
  const bool farthest = st.last >= k1, nearest = st.first <= k0;
  typename V::I index;
  std::memcpy(&index, sw.index, sizeof index);
  F q1 = {}, q0 = {}, s1[3] = {}, s0[3] = {};
  for (int j = 0; j < 4; ++j) {
    if (ay.w[j] == 0) continue;
    const float wy = ay.w[j];
    const float* color = pyr.color(L).ptr<float>(ty + j) + tx;
    const float* last = farthest ? nullptr : pyr.plane(L, st.last).ptr<float>(ty + j) + tx;
    const float* before = nearest ? nullptr : pyr.plane(L, st.first - 1).ptr<float>(ty + j) + tx;
    for (int i = 0; i < sw.slots; ++i) {
      const F w = V::Load(sw.w[i]) * wy;
      auto texel = [&](const float* row, int channel) __attribute__((always_inline)) {
        return __builtin_shuffle(V::Load(row + channel * width + i), index);
      };
      F col[3];
      for (int ch = 0; ch < 3; ++ch) {
        col[ch] = texel(color, ch);
        s.f[ch] += w * col[ch];
      }
      if (last) {
        q1 += w * texel(last, 0);
        for (int ch = 0; ch < 3; ++ch) s1[ch] += w * texel(last, 1 + ch);
      } else {
        q1 += w;
        for (int ch = 0; ch < 3; ++ch) s1[ch] += w * col[ch];
      }
      if (before) {
        q0 += w * texel(before, 0);
        for (int ch = 0; ch < 3; ++ch) s0[ch] += w * texel(before, 1 + ch);
      }
    }
  }
  s.a = q1 - q0;
  s.n = q0;
  for (int ch = 0; ch < 3; ++ch) s.c[ch] = s1[ch] - s0[ch];
}

// True when no footprint of the packet meets the group or a nearer plane
// (every tap of every lane is on a farther plane): the step then adds exact
// zeros and leaves t as it is, so it is skipped, and its mean colour (the next
// step's parent) is only computed if a later step needs it. Claiming a touch
// that is not there costs a step but changes nothing.
bool Untouched(const PlanePyramid& pyr, const Step& st, int x0, int y0) {
  if (st.level == 0) {
    const AxisWeights& ax = st.x[0];
    const AxisWeights& ay = st.y[0];
    int i0 = 4, i1 = -1;
    for (int i = 0; i < 4; ++i)
      if (ax.w[i] != 0) {
        i0 = std::min(i0, i);
        i1 = i;
      }
    for (int j = 0; j < 4; ++j) {
      if (ay.w[j] == 0) continue;
      const uint8_t* P = pyr.index().ptr<uint8_t>(y0 + ay.j0 + j) + x0 + ax.j0;
      uint8_t lo = 255;
      for (int x = i0; x < i1 + kLanes; ++x) lo = std::min(lo, P[x]);
      if (lo <= st.last) return false;
    }
    return true;
  }
  if (st.last == pyr.plane_count() - 1) return false;
  const int L = st.level, p = x0 & ((1 << L) - 1);
  const AxisWeights& ay = st.y[y0 & ((1 << L) - 1)];
  const int ty = (y0 >> L) + ay.j0, tx = (x0 >> L) + st.packet.first[p];
  for (int j = 0; j < 4; ++j) {
    if (ay.w[j] == 0) continue;
    const float* q = pyr.plane(L, st.last).ptr<float>(ty + j) + tx;  // Q, the first channel
    for (int i = 0; i < st.packet.texels[p]; ++i)
      if (q[i] > 0) return false;
  }
  return true;
}

// The beams that a packet whose reach holds planes k0 .. k1 sees wholly hit
// (the group of each such beam that holds k0 also holds k1), summed into one
// kernel: each contributes w F and is spent, so their sum is the colour image
// filtered by the sum of their weights, read once per tap instead of once per
// beam. At level 0 the taps are the same for every lane; at level L they
// depend on the lanes' phases: on level 1 there is one kernel per row phase
// and lane phase (SeeWholeLevel1), on levels 2 to kMaxSummedLevel one per row
// phase with per-lane weights (levels above it keep one step per beam).
// `rest`: the other beams, in ray order.
struct WholeTap {
  int dy, dx;       // level 0: pixels; level L: texels, from the packet's (y0 >> L, x0 >> L)
  int offset;       // dy rows and dx columns of the level's images, in floats
  float w[kLanes];  // per lane
};
struct WholeBeams {
  int level = -1;                         // -1: no beam summed
  std::vector<int> rest;                  // the beams not summed
  std::vector<std::vector<WholeTap>> by;  // level L >= 2: per row phase (y0 & (2^L - 1))
  std::vector<BaseTap> base;              // level 0: one weight for every lane
  // Level 1: per row phase and lane phase q (pixel x & 1), the kernel of the
  // packet's 8 lanes of phase q, whose texels are consecutive (so one weight
  // a tap and one vector load; offsets from the first such lane's texel).
  std::vector<BaseTap> phase[2][2];
};

// Packets start at multiples of kLanes = 2^4 pixels, so up to level 4 every
// packet has the pad's phase and a kernel is needed per row phase only.
constexpr int kMaxSummedLevel = 4;

// Ray r's group holding plane k (a ray's groups cover every plane).
int GroupHolding(const FootprintRays& rays, int r, int k) {
  int gi = rays.group_begin[r];
  while (rays.groups[gi].last < k) ++gi;
  return gi;
}

// The summed kernel of `beams` (weight, step) for row phase py and packet
// phase p: accumulated in double on a dense box, then its nonzero taps in
// row-major order.
std::vector<WholeTap> SumTaps(const std::vector<std::pair<float, const Step*>>& beams, int py, int p,
                              int stride) {
  int y0 = 1 << 30, y1 = -(1 << 30), x0 = 1 << 30, x1 = -(1 << 30);
  for (const auto& [w, st] : beams) {
    const int a = st->level == 0 ? st->x[0].j0 : st->packet.first[p];
    y0 = std::min(y0, st->y[py].j0);
    y1 = std::max(y1, st->y[py].j0 + 3);
    x0 = std::min(x0, a);
    x1 = std::max(x1, st->level == 0 ? a + 3 : a + st->packet.texels[p] - 1);
  }
  const int cols = x1 - x0 + 1, rows = y1 - y0 + 1;
  std::vector<double> k(size_t(cols) * rows * kLanes, 0.0);
  for (const auto& [w, st] : beams) {
    const AxisWeights& ay = st->y[py];
    for (int j = 0; j < 4; ++j) {
      double* row = &k[size_t(ay.j0 + j - y0) * cols * kLanes];
      const double wy = double(w) * ay.w[j];
      if (st->level == 0) {
        for (int i = 0; i < 4; ++i)
          for (int l = 0; l < kLanes; ++l)
            row[size_t(st->x[0].j0 + i - x0) * kLanes + l] += wy * st->x[0].w[i];
      } else {
        const std::vector<float>& lw = st->packet.lanes[p];
        for (int i = 0; i < st->packet.texels[p]; ++i)
          for (int l = 0; l < kLanes; ++l)
            row[size_t(st->packet.first[p] + i - x0) * kLanes + l] += wy * lw[i * kLanes + l];
      }
    }
  }
  std::vector<WholeTap> taps;
  for (int j = 0; j < rows; ++j)
    for (int i = 0; i < cols; ++i) {
      const double* v = &k[(size_t(j) * cols + i) * kLanes];
      if (std::all_of(v, v + kLanes, [](double d) { return d == 0; })) continue;
      WholeTap t{y0 + j, x0 + i, (y0 + j) * stride + x0 + i, {}};
      for (int l = 0; l < kLanes; ++l) t.w[l] = float(v[l]);
      taps.push_back(t);
    }
  return taps;
}

// `stride[L]`: floats a row of the padded level-0 images (L = 0) and of
// level L's colour; `pad`: the pyramid's, which fixes the packets' phase.
// Level 1: the summed kernel of row phase py for the lanes of phase q, in
// double on a dense box, then its nonzero taps in row-major order: lane l's
// weights are those of SumTaps, summed in the same order.
std::vector<BaseTap> PhaseTaps(const std::vector<std::pair<float, const Step*>>& beams, int py, int q,
                               int stride) {
  int y0 = 1 << 30, y1 = -(1 << 30), x0 = 1 << 30, x1 = -(1 << 30);
  for (const auto& [w, st] : beams) {
    y0 = std::min(y0, st->y[py].j0);
    y1 = std::max(y1, st->y[py].j0 + 3);
    x0 = std::min(x0, st->x[q].j0);
    x1 = std::max(x1, st->x[q].j0 + 3);
  }
  const int cols = x1 - x0 + 1, rows = y1 - y0 + 1;
  std::vector<double> k(size_t(cols) * rows, 0.0);
  for (const auto& [w, st] : beams) {
    const AxisWeights &ay = st->y[py], &ax = st->x[q];
    for (int j = 0; j < 4; ++j) {
      const double wy = double(w) * ay.w[j];
      for (int i = 0; i < 4; ++i) k[size_t(ay.j0 + j - y0) * cols + ax.j0 + i - x0] += wy * ax.w[i];
    }
  }
  std::vector<BaseTap> taps;
  for (int j = 0; j < rows; ++j)
    for (int i = 0; i < cols; ++i)
      if (const double v = k[size_t(j) * cols + i]; v != 0)
        taps.push_back({float(v), (y0 + j) * stride + x0 + i});
  return taps;
}

WholeBeams MakeWholeBeams(const FootprintRays& rays, const std::vector<Step>& steps, int k0, int k1,
                          const std::vector<int>& stride, int pad) {
  WholeBeams wb;
  const int level = rays.footprint[k0].level;
  std::vector<std::pair<float, const Step*>> beams;
  for (int r = 0; r < rays.ray_count(); ++r) {
    const int gi = GroupHolding(rays, r, k0);
    if (level <= kMaxSummedLevel && steps[gi].last >= k1)
      beams.push_back({rays.weight[r], &steps[gi]});
    else
      wb.rest.push_back(r);
  }
  if (beams.empty()) return wb;
  wb.level = level;
  if (level == 0) {
    for (const WholeTap& t : SumTaps(beams, 0, 0, stride[0])) wb.base.push_back({t.w[0], t.offset});
    return wb;
  }
  if (level == 1) {
    for (int py = 0; py < 2; ++py)
      for (int q = 0; q < 2; ++q) wb.phase[py][q] = PhaseTaps(beams, py, q, stride[1]);
    return wb;
  }
  const int phases = 1 << level;
  for (int py = 0; py < phases; ++py) wb.by.push_back(SumTaps(beams, py, pad & (phases - 1), stride[level]));
  return wb;
}

// A summed kernel's colour: tap(t, r, g, b) adds tap t's products to the
// three channels' sums. The sums are taken in local accumulators, two per
// channel for the even and odd taps (GCC kept the caller's array on the
// stack, each tap then waiting on a store; one accumulator a channel waits
// on the previous tap's add), and their totals returned in r, g, b.
template <class F, class T, class Tap>
LGTSIM_INLINE void SumKernel(const std::vector<T>& taps, Tap tap, F& r, F& g, F& b) {
  F r0 = {}, g0 = {}, b0 = {}, r1 = {}, g1 = {}, b1 = {};
  const int n = int(taps.size());
  int i = 0;
  for (; i + 1 < n; i += 2) {
    tap(taps[i], r0, g0, b0);
    tap(taps[i + 1], r1, g1, b1);
  }
  if (i < n) tap(taps[i], r0, g0, b0);
  r = r0 + r1;
  g = g0 + g1;
  b = b0 + b1;
}

// The kernel with one weight per tap (levels 0 and 1) over the lanes' vector
// loads from each channel's c[ch] + offset.
template <int W>
LGTSIM_INLINE void SumBaseKernel(const std::vector<BaseTap>& taps, const float* c0, const float* c1,
                                 const float* c2, typename Slice<W>::F rgb[3]) {
  using V = Slice<W>;
  using F = typename V::F;
  auto tap = [&](const BaseTap& t, F& r, F& gr, F& b) __attribute__((always_inline)) {
    const F w = F{} + t.w;
    r += w * V::Load(c0 + t.offset);
    gr += w * V::Load(c1 + t.offset);
    b += w * V::Load(c2 + t.offset);
  };
  SumKernel(taps, tap, rgb[0], rgb[1], rgb[2]);
}

// The summed whole beams' colour for the slice h of the packet at padded
// (x0, y0), added to acc; level 1: SeeWholeLevel1, per packet.
template <int W>
LGTSIM_INLINE void SeeWhole(const GatherContext& g, const WholeBeams& wb, int x0, int y0, int h,
                            typename Slice<W>::F acc[3]) {
  using V = Slice<W>;
  using F = typename V::F;
  const PlanePyramid& pyr = g.pyramid;
  F r = {}, gr = {}, b = {};
  if (wb.level == 0) {
    const int at = y0 * pyr.index().cols + x0 + h;
    F rgb[3];
    SumBaseKernel<W>(wb.base, g.channel[0] + at, g.channel[1] + at, g.channel[2] + at, rgb);
    r = rgb[0];
    gr = rgb[1];
    b = rgb[2];
  } else if (wb.level > 1) {
    const int L = wb.level, width = pyr.width(L);
    const float* c0 = pyr.color(L).ptr<float>(y0 >> L) + (x0 >> L);
    const float *c1 = c0 + width, *c2 = c0 + 2 * width;
    auto tap = [&](const WholeTap& t, F& tr, F& tg, F& tb) __attribute__((always_inline)) {
      const F w = V::Load(t.w + h);
      tr += w * c0[t.offset];
      tg += w * c1[t.offset];
      tb += w * c2[t.offset];
    };
    SumKernel(wb.by[y0 & ((1 << L) - 1)], tap, r, gr, b);
  }
  acc[0] += r;
  acc[1] += gr;
  acc[2] += b;
}

// Level 1, per packet: for each lane phase q the packet's 8 lanes of that
// phase (l_q, l_q + 2, ...) read consecutive texels, so their kernel has one
// weight per tap and a tap is one 8-lane load per channel; the sums go to
// their lanes in `sum` (channel-major, kLanes per channel). Every lane sums
// the same products in the same order whatever the kernel's width.
LGTSIM_INLINE void SeeWholeLevel1(const GatherContext& g, const WholeBeams& wb, int x0, int y0,
                                  float sum[3 * kLanes]) {
  using F = Slice<kLanes / 2>::F;
  const PlanePyramid& pyr = g.pyramid;
  const int width = pyr.width(1);
  for (int q = 0; q < 2; ++q) {
    const int lq = (q - x0) & 1;  // the first lane of phase q
    const float* c0 = pyr.color(1).ptr<float>(y0 >> 1) + ((x0 + lq) >> 1);
    F rgb[3];
    SumBaseKernel<kLanes / 2>(wb.phase[y0 & 1][q], c0, c0 + width, c0 + 2 * width, rgb);
    for (int ch = 0; ch < 3; ++ch)
      for (int l = 0; l < kLanes / 2; ++l) sum[ch * kLanes + lq + 2 * l] = rgb[ch][l];
  }
}

// The slice h .. h + W - 1 of a packet of kLanes adjacent pixels from
// (cx, cy), whose planes within reach are k0 .. k1: the summed whole beams,
// then every other beam, group after group, until all of the slice's beams
// are spent. Lanes outside the image are computed and dropped. Packets
// start at multiples of kLanes whatever the window, so a pixel's sums are
// the same in any crop and with any thread count and vector width.
// Untouched for the packet, once per group whatever the slices.
struct UntouchedMemo {
  std::vector<int8_t> known;  // per group: -1 not yet asked, else the answer
  template <class Ask>
  bool Of(int gi, Ask ask) {
    if (known[gi] < 0) known[gi] = ask() ? 1 : 0;
    return known[gi] == 1;
  }
};

// `whole1`: the packet's level-1 summed beams (SeeWholeLevel1), when its
// kernel is on level 1.
template <int W>
LGTSIM_INLINE void GatherSlice(const GatherContext& g, int cx, int cy, int h, int k0, int k1,
                               UntouchedMemo& untouched, const float* whole1, float* out) {
  using V = Slice<W>;
  using F = typename V::F;
  const PlanePyramid& pyr = g.pyramid;
  const int pad = pyr.pad(), x0 = cx + pad, y0 = cy + pad, pixel = y0 * pyr.index().cols + x0 + h;
  const WholeBeams& wb = g.whole[k0 * pyr.plane_count() + k1];
  F acc[3] = {}, center[3];
  if (wb.level == 1)
    for (int ch = 0; ch < 3; ++ch) acc[ch] = V::Load(whole1 + ch * kLanes + h);
  else
    SeeWhole<W>(g, wb, x0, y0, h, acc);
  for (int ch = 0; ch < 3; ++ch) center[ch] = V::Load(pyr.channel(ch).ptr<float>(y0) + x0 + h);
  const F zero = {}, one = zero + 1.f, eps = zero + 1e-7f;
  for (const int r : wb.rest) {
    const float weight = g.rays.weight[r];
    F t = one, parent[3] = {center[0], center[1], center[2]};
    int pending = -1;  // a skipped group whose mean colour is the parent, not yet computed
    auto see = [&](int gi, typename V::Seen& s) __attribute__((always_inline)) {
      const Step& st = g.steps[gi];
      s = typename V::Seen{};
      if (st.level == 0)
        SeeBase<W>(g, st, k0, k1, pixel, s);
      else
        SeeLevel<W>(pyr, st, k0, k1, x0, y0, h, s);
    };
    for (int gi = g.rays.group_begin[r]; gi < g.rays.group_begin[r + 1]; ++gi) {
      const Step& st = g.steps[gi];
      if (st.last < k0) continue;                          // nearer than every plane in reach
      const bool whole = st.first <= k0 && st.last >= k1;  // every tap hits (a level kept per beam)
      if (!whole && st.last < k1 && untouched.Of(gi, [&] { return Untouched(pyr, st, x0, y0); })) {
        pending = gi;
        continue;
      }
      typename V::Seen s;
      see(gi, s);
      if (pending >= 0 && V::Any(s.n > zero)) {
        typename V::Seen q;
        see(pending, q);
        for (int ch = 0; ch < 3; ++ch) parent[ch] = q.f[ch];
      }
      pending = -1;
      const F wt = weight * t;
      for (int ch = 0; ch < 3; ++ch) {
        acc[ch] += wt * (s.c[ch] + s.n * parent[ch]);
        parent[ch] = s.f[ch];
      }
      if (whole) break;                                                         // a wholly hit beam is spent
      const F left = one - s.a - s.n, next = t * V::Select(left > zero, left);  // t max(0, 1 - A - N)
      t = V::Select(next > eps, next);  // a spent beam adds exact zeros from here on
      if (!V::Any(t > zero)) break;
    }
  }
  for (int l = 0; l < W; ++l)
    for (int ch = 0; ch < 3; ++ch) out[3 * (h + l) + ch] = acc[ch][l];
}

// The packet's planes within reach: the nearest and farthest over its
// `lanes` pixels inside the image.
std::pair<int, int> PacketPlanes(const GatherContext& g, int cx, int cy, int lanes) {
  const uint8_t* first = g.first_plane.ptr<uint8_t>(cy) + cx;
  const uint8_t* last = g.last_plane.ptr<uint8_t>(cy) + cx;
  return {*std::min_element(first, first + lanes), *std::max_element(last, last + lanes)};
}

// All kLanes lanes of a packet into out (3 kLanes floats), in slices of W.
template <int W>
LGTSIM_INLINE void GatherPacketOf(const GatherContext& g, int cx, int cy, int lanes, float* out) {
  const auto [k0, k1] = PacketPlanes(g, cx, cy, lanes);
  thread_local UntouchedMemo untouched;
  untouched.known.assign(g.steps.size(), -1);
  const PlanePyramid& pyr = g.pyramid;
  const WholeBeams& wb = g.whole[k0 * pyr.plane_count() + k1];
  float whole1[3 * kLanes];
  if (wb.level == 1) SeeWholeLevel1(g, wb, cx + pyr.pad(), cy + pyr.pad(), whole1);
  for (int h = 0; h < kLanes; h += W) GatherSlice<W>(g, cx, cy, h, k0, k1, untouched, whole1, out);
}
void GatherPacket(const GatherContext& g, int cx, int cy, int lanes, float* out) {
  GatherPacketOf<kLanes / 2>(g, cx, cy, lanes, out);
}
// The AVX-512 kernel's 16-lane slices for the build's target.
void GatherPacket16(const GatherContext& g, int cx, int cy, int lanes, float* out) {
  GatherPacketOf<kLanes>(g, cx, cy, lanes, out);
}
__attribute__((target("avx512f,avx512bw,avx512vl,avx512dq"))) void GatherPacketAvx512(const GatherContext& g,
                                                                                      int cx, int cy,
                                                                                      int lanes, float* out) {
  GatherPacketOf<kLanes>(g, cx, cy, lanes, out);
}

bool HasAvx512() {
  return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
         __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("avx512dq");
}

}  // namespace

int FootprintPad(const FootprintRays& rays) { return rays.reach_px() + kLanes; }

PyramidPlanes PyramidPlanesFor(const FootprintRays& rays) {
  const int np = rays.plane_count;
  PyramidPlanes wanted(rays.max_level(), std::vector<bool>(std::max(0, np - 1)));
  for (const FootprintGroup& g : rays.groups) {
    const int L = g.footprint.level;
    if (L == 0) continue;
    if (g.last < np - 1) wanted[L - 1][g.last] = true;
    if (g.first > 0) wanted[L - 1][g.first - 1] = true;
  }
  return wanted;
}

bool FootprintKernelAvailable(FootprintKernel kernel) {
  return kernel != FootprintKernel::kAvx512 || HasAvx512();
}

cv::Mat GatherFootprints(const FootprintRays& rays, const cv::Mat& color, const PlaneStack& stack,
                         const PlanePyramid& pyramid, cv::Rect window, FootprintKernel kernel) {
  const cv::Mat& plane_index = stack.index;
  if (kernel == FootprintKernel::kAuto)
    kernel = HasAvx512() ? FootprintKernel::kAvx512 : FootprintKernel::kPortable;
  Require(FootprintKernelAvailable(kernel), "this CPU lacks AVX-512 (F, BW, VL, DQ)");
  Require(color.type() == CV_32FC3 && plane_index.type() == CV_8UC1,
          "gather needs float RGB and a plane map");
  Require(color.size() == plane_index.size() && color.size() == pyramid.size(),
          "colour, plane map and pyramid differ in size");
  Require(pyramid.levels() >= rays.max_level(), "the plane pyramid has too few levels for these footprints");
  Require(pyramid.pad() >= FootprintPad(rays),
          "the plane pyramid's border pad is narrower than FootprintPad");
  Require(rays.plane_count == pyramid.plane_count(),
          "the pyramid and the footprints have different plane counts");
  Require(pyramid.Covers(PyramidPlanesFor(rays)), "the plane pyramid lacks planes these footprints read");
  const cv::Rect full(0, 0, color.cols, color.rows);
  if (window.empty()) window = full;
  Require((window & full) == window, "the crop window lies outside the image");
  // Planes nearer than every plane within reach of a pixel are skipped: no
  // footprint can meet them, so they change neither the sum nor t.
  const int reach = rays.reach_px();
  // Likewise a group holding every plane from the nearest to the farthest
  // within reach is wholly hit.
  cv::Mat first_plane, last_plane;
  const cv::Mat reach_box = cv::getStructuringElement(cv::MORPH_RECT, {2 * reach + 1, 2 * reach + 1});
  const int border = pyramid.border() == BorderRule::kClamp ? cv::BORDER_REPLICATE : cv::BORDER_REFLECT;
  cv::erode(plane_index, first_plane, reach_box, {-1, -1}, 1, border);
  cv::dilate(plane_index, last_plane, reach_box, {-1, -1}, 1, border);
  std::vector<Step> steps;
  steps.reserve(rays.groups.size());
  for (const FootprintGroup& group : rays.groups) steps.push_back(MakeStep(group, pyramid.index().cols));
  // The packets: kLanes pixels from each multiple of kLanes that the window meets.
  const int np = rays.plane_count, px0 = window.x / kLanes * kLanes, px1 = window.x + window.width;
  auto packet_planes = [&](int x, int y) {
    const int lanes = std::min(kLanes, color.cols - x);
    const uint8_t* f = first_plane.ptr<uint8_t>(y) + x;
    const uint8_t* l = last_plane.ptr<uint8_t>(y) + x;
    return std::make_pair(int(*std::min_element(f, f + lanes)), int(*std::max_element(l, l + lanes)));
  };
  std::vector<char> used(size_t(np) * np, 0);
  for (int y = window.y; y < window.y + window.height; ++y)
    for (int x = px0; x < px1; x += kLanes) {
      const auto [k0, k1] = packet_planes(x, y);
      used[k0 * np + k1] = 1;
    }
  std::vector<WholeBeams> whole(size_t(np) * np);
  std::vector<int> strides{pyramid.index().cols};
  for (int L = 1; L <= pyramid.levels(); ++L) strides.push_back(int(pyramid.color(L).step1()));
  tbb::parallel_for(0, np * np, [&](int i) {
    if (used[i]) whole[i] = MakeWholeBeams(rays, steps, i / np, i % np, strides, pyramid.pad());
  });
  for (int ch = 0; ch < 3; ++ch)
    Require(pyramid.channel(ch).isContinuous() && pyramid.plane_map().isContinuous(),
            "the pyramid's level 0 is not continuous");
  const GatherContext g{
      rays,
      pyramid,
      steps,
      whole,
      first_plane,
      last_plane,
      pyramid.plane_map().ptr<float>(),
      {pyramid.channel(0).ptr<float>(), pyramid.channel(1).ptr<float>(), pyramid.channel(2).ptr<float>()}};
  cv::Mat out(window.size(), CV_32FC3);
  tbb::parallel_for(tbb::blocked_range<int>(0, window.height), [&](const tbb::blocked_range<int>& rows) {
    float packet[3 * kLanes];
    for (int y = rows.begin(); y < rows.end(); ++y) {
      float* o = out.ptr<float>(y);
      for (int x = px0; x < px1; x += kLanes) {
        const int lanes = std::min(kLanes, color.cols - x);
        if (kernel == FootprintKernel::kAvx512)
          GatherPacketAvx512(g, x, window.y + y, lanes, packet);
        else if (kernel == FootprintKernel::kPortable16)
          GatherPacket16(g, x, window.y + y, lanes, packet);
        else
          GatherPacket(g, x, window.y + y, lanes, packet);
        const int l0 = std::max(x, window.x), l1 = std::min(x + lanes, px1);
        std::copy(packet + 3 * (l0 - x), packet + 3 * (l1 - x), o + 3 * (l0 - window.x));
      }
    }
  });
  return out;
}

}  // namespace lgtsim
