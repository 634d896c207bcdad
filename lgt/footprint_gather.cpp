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
    // A tap's sample lies within a sample spacing (2^L) of the box's edge,
    // and a level-L sample's box reaches 2^(L-1) + 1/2 px beyond it.
    const double texel = f.level == 0 ? 1.0 : std::ldexp(1.5, f.level) + 0.5;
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

void MatchSpread(FootprintRays& rays, int k);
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

namespace {

// Level L >= 1 is not decimated: at every padded pixel p it holds the mean
// over the 2^L x 2^L box of pixels p - 2^(L-1) .. p + 2^(L-1) - 1 (its
// centre half a pixel up and left of p), channel after channel in one
// continuous CV_32FC1 Mat of `channels` times the padded image's rows. A
// footprint then reads the same offsets from every pixel, so its image moves
// with its input (a decimated pyramid moves a point to its texel's centre).
// Level 1 comes from the pixels, level L from L - 1 as the mean of its four
// boxes, 2^(L-2) px from p on each axis (a trous): the same additions in the
// same order at every pixel, whatever the threads. Rows and columns beyond
// the padded image repeat its last (no footprint reads there: the pad covers
// their reach). Hand-written: OpenCV's boxFilter keeps running sums whose
// rounding depends on where its threads' stripes begin.
//
// out[x] = 0.25 (a[x - h] + a[x + h] + b[x - h] + b[x + h]) over `cols`,
// the indices clamped to the row; `lo` = h here, h = 1/2 read as x - 1, x.
// The clamp-free middle is its own loop so that it vectorises.
inline void QuadMean(const float* a, const float* b, float* out, int cols, int lo, int hi) {
  auto at = [&](int x) {
    const int xa = std::max(x - lo, 0), xb = std::min(x + hi, cols - 1);
    out[x] = 0.25f * (a[xa] + a[xb] + b[xa] + b[xb]);
  };
  const int x0 = std::min(lo, cols), x1 = std::max(x0, cols - hi);
  for (int x = 0; x < x0; ++x) at(x);
  for (int x = x0; x < x1; ++x) out[x] = 0.25f * (a[x - lo] + a[x + hi] + b[x - lo] + b[x + hi]);
  for (int x = x1; x < cols; ++x) at(x);
}

// Level 1 of `channels` planes that `row(y, c)` gives (floats, `cols` a
// row), each value times the row's mask (`mask(y)`, 1 or 0 per pixel) when
// `masked`.
template <class Row, class Mask>
cv::Mat BoxLevel1(int rows, int cols, int channels, Row row, Mask mask, bool masked) {
  cv::Mat out(channels * rows, cols, CV_32FC1);
  tbb::parallel_for(0, rows, [&](int y) {
    const int ya = std::max(y - 1, 0);
    std::vector<float> a(cols), b(cols);
    for (int c = 0; c < channels; ++c) {
      const float *r0 = row(ya, c), *r1 = row(y, c);
      if (masked) {
        const float *m0 = mask(ya), *m1 = mask(y);
        for (int x = 0; x < cols; ++x) {
          a[x] = m0[x] * r0[x];
          b[x] = m1[x] * r1[x];
        }
        r0 = a.data();
        r1 = b.data();
      }
      QuadMean(r0, r1, out.ptr<float>(c * rows + y), cols, 1, 0);
    }
  });
  return out;
}
cv::Mat BoxLevelUp(const cv::Mat& in, int rows, int cols, int channels, int level) {
  const int h = 1 << (level - 2);
  cv::Mat out(in.size(), CV_32FC1);
  tbb::parallel_for(0, rows, [&](int y) {
    const int ya = std::max(y - h, 0), yb = std::min(y + h, rows - 1);
    for (int c = 0; c < channels; ++c)
      QuadMean(in.ptr<float>(c * rows + ya), in.ptr<float>(c * rows + yb), out.ptr<float>(c * rows + y), cols,
               h, h);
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
  const int rows = padded_color.rows, cols = padded_color.cols;
  auto colour_row = [&](int y, int c) { return channels_[c].ptr<float>(y); };
  color_.push_back(BoxLevel1(
      rows, cols, 3, colour_row, [](int) { return (const float*)nullptr; }, false));
  for (int L = 2; L <= levels; ++L) color_.push_back(BoxLevelUp(color_.back(), rows, cols, 3, L));
  auto want = [&](int L, int k) {
    return wanted.empty() || (k < int(wanted[L - 1].size()) && wanted[L - 1][k]);
  };
  // Plane by plane: level 1 of [P <= k] (Q) and I [P <= k] (S r, g, b) from
  // the pixels, each further level from the one below, kept where wanted.
  tbb::parallel_for(0, plane_count - 1, [&](int k) {
    int top = 0;
    for (int L = 1; L <= levels; ++L)
      if (want(L, k)) top = L;
    if (top == 0) return;
    cv::Mat mask;  // [P <= k]
    cv::compare(plane_map_, float(k), mask, cv::CMP_LE);
    mask.convertTo(mask, CV_32FC1, 1.0 / 255);
    auto row = [&](int y, int c) { return c == 0 ? mask.ptr<float>(y) : channels_[c - 1].ptr<float>(y); };
    // Q = the mean of the mask (times itself), S = the mean of I times it.
    auto masked = [&](int y) { return static_cast<const float*>(mask.ptr<float>(y)); };
    cv::Mat level = BoxLevel1(rows, cols, 4, row, masked, true);
    for (int L = 1; L <= top; ++L) {
      if (L > 1) level = BoxLevelUp(level, rows, cols, 4, L);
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
// L >= 1 (footprints 1 to 2 texels wide) the samples are the texels' means,
// at their centres, read the same way.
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

// One beam's step on one plane group, the same for every pixel: its taps,
// each a weight and an offset in the padded images (row-major, `stride`
// floats a row) from the pixel, in the order every sum takes them (rows,
// then columns). On level L the samples are the level's box means 2^L px
// apart, whose centres lie half a pixel up and left of their pixel.
constexpr int kLanes = 16;

struct BaseTap {
  float w;
  int offset;
};
struct BaseTaps {
  int n = 0;
  BaseTap tap[16];
};
BaseTaps TapsOf(const AxisWeights& ax, const AxisWeights& ay, int stride, int spacing) {
  BaseTaps t;
  for (int j = 0; j < 4; ++j) {
    if (ay.w[j] == 0) continue;
    for (int i = 0; i < 4; ++i) {
      const float w = ax.w[i] * ay.w[j];
      if (w != 0) t.tap[t.n++] = {w, ((ay.j0 + j) * stride + ax.j0 + i) * spacing};
    }
  }
  return t;
}

struct Step {
  int first, last;  // the planes of the beam's group
  int level;
  AxisWeights x, y;  // per axis, over samples 2^level px apart
  BaseTaps taps;
};

Step MakeStep(const FootprintGroup& group, int stride) {
  const Footprint& f = group.footprint;
  Step s{group.first, group.last, f.level, {}, {}, {}};
  if (f.level == 0) {
    s.x = TentWeights(f.ox, f.wx);
    s.y = TentWeights(f.oy, f.wy);
  } else {
    // Sample j (j 2^L px from the pixel) has its centre at j 2^L - 1/2.
    const double n = std::ldexp(1.0, f.level);
    s.x = TentWeights((f.ox + 0.5) / n, f.wx / n);
    s.y = TentWeights((f.oy + 0.5) / n, f.wy / n);
  }
  s.taps = TapsOf(s.x, s.y, stride, 1 << f.level);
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
  size_t level_floats;  // floats from one channel of a level L >= 1 to the next (the padded image's)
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

// Level L >= 1: each tap is one vector load per channel from the level's
// box means, cumulative up to the group's last plane (1 and the mean colour
// for the farthest plane) and up to the plane before its first (0 for the
// nearest). When the group's last plane is at or beyond k1, the farthest
// plane within the packet's reach, the cumulative means up to it are exactly
// 1 and the mean colour (the same sums of the same pixels), and when its
// first is at or before k0, those before it are exactly 0, so that part of
// the pyramid need not be read. A = Q_last - Q_before, N = Q_before,
// C = S_last - S_before, F the mean colour.
template <int W>
LGTSIM_INLINE void SeeLevel(const GatherContext& g, const Step& st, int k0, int k1, int pixel,
                            typename Slice<W>::Seen& s) {
  using V = Slice<W>;
  using F = typename V::F;
  const PlanePyramid& pyr = g.pyramid;
  const size_t plane = g.level_floats;
  const float* color = pyr.color(st.level).ptr<float>() + pixel;
  const float* last = st.last >= k1 ? nullptr : pyr.plane(st.level, st.last).ptr<float>() + pixel;
  const float* before = st.first <= k0 ? nullptr : pyr.plane(st.level, st.first - 1).ptr<float>() + pixel;
  F q1 = {}, q0 = {}, s1[3] = {}, s0[3] = {};
  for (int t = 0; t < st.taps.n; ++t) {
    const BaseTap tap = st.taps.tap[t];
    const F w = F{} + tap.w;
    F col[3];
    for (int ch = 0; ch < 3; ++ch) {
      col[ch] = V::Load(color + ch * plane + tap.offset);
      s.f[ch] += w * col[ch];
    }
    if (last) {
      q1 += w * V::Load(last + tap.offset);
      for (int ch = 0; ch < 3; ++ch) s1[ch] += w * V::Load(last + (1 + ch) * plane + tap.offset);
    } else {
      q1 += w;
      for (int ch = 0; ch < 3; ++ch) s1[ch] += w * col[ch];
    }
    if (before) {
      q0 += w * V::Load(before + tap.offset);
      for (int ch = 0; ch < 3; ++ch) s0[ch] += w * V::Load(before + (1 + ch) * plane + tap.offset);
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
bool Untouched(const GatherContext& g, const Step& st, int pixel) {
  const PlanePyramid& pyr = g.pyramid;
  if (st.level == 0) {
    const uint8_t* P = pyr.index().ptr<uint8_t>() + pixel;
    for (int t = 0; t < st.taps.n; ++t) {
      uint8_t lo = 255;
      for (int l = 0; l < kLanes; ++l) lo = std::min(lo, P[st.taps.tap[t].offset + l]);
      if (lo <= st.last) return false;
    }
    return true;
  }
  if (st.last == pyr.plane_count() - 1) return false;
  const float* q = pyr.plane(st.level, st.last).ptr<float>() + pixel;  // Q, the first channel
  for (int t = 0; t < st.taps.n; ++t)
    for (int l = 0; l < kLanes; ++l)
      if (q[st.taps.tap[t].offset + l] > 0) return false;
  return true;
}

// The beams that a packet whose reach holds planes k0 .. k1 sees wholly hit
// (the group of each such beam that holds k0 also holds k1), summed into one
// kernel: each contributes w F and is spent, so their sum is the colour image
// (of their level) filtered by the sum of their weights, read once per tap
// instead of once per beam. `rest`: the other beams, in ray order.
struct WholeBeams {
  int level = -1;             // -1: no beam summed
  std::vector<int> rest;      // the beams not summed
  std::vector<BaseTap> taps;  // one weight for every lane
};

// Ray r's group holding plane k (a ray's groups cover every plane).
int GroupHolding(const FootprintRays& rays, int r, int k) {
  int gi = rays.group_begin[r];
  while (rays.groups[gi].last < k) ++gi;
  return gi;
}

// The summed kernel of `beams` (weight, step; one level): accumulated in
// double on a dense box of samples, then its nonzero taps in row-major order.
std::vector<BaseTap> SumTaps(const std::vector<std::pair<float, const Step*>>& beams, int stride) {
  int y0 = 1 << 30, y1 = -(1 << 30), x0 = 1 << 30, x1 = -(1 << 30);
  for (const auto& [w, st] : beams) {
    y0 = std::min(y0, st->y.j0);
    y1 = std::max(y1, st->y.j0 + 3);
    x0 = std::min(x0, st->x.j0);
    x1 = std::max(x1, st->x.j0 + 3);
  }
  const int cols = x1 - x0 + 1, rows = y1 - y0 + 1, spacing = 1 << beams[0].second->level;
  std::vector<double> k(size_t(cols) * rows, 0.0);
  for (const auto& [w, st] : beams)
    for (int j = 0; j < 4; ++j) {
      const double wy = double(w) * st->y.w[j];
      for (int i = 0; i < 4; ++i) k[size_t(st->y.j0 + j - y0) * cols + st->x.j0 + i - x0] += wy * st->x.w[i];
    }
  std::vector<BaseTap> taps;
  for (int j = 0; j < rows; ++j)
    for (int i = 0; i < cols; ++i)
      if (const double v = k[size_t(j) * cols + i]; v != 0)
        taps.push_back({float(v), ((y0 + j) * stride + x0 + i) * spacing});
  return taps;
}

WholeBeams MakeWholeBeams(const FootprintRays& rays, const std::vector<Step>& steps, int k0, int k1,
                          int stride) {
  WholeBeams wb;
  std::vector<std::pair<float, const Step*>> beams;
  for (int r = 0; r < rays.ray_count(); ++r) {
    const int gi = GroupHolding(rays, r, k0);
    if (steps[gi].last >= k1)
      beams.push_back({rays.weight[r], &steps[gi]});
    else
      wb.rest.push_back(r);
  }
  if (beams.empty()) return wb;
  wb.level = beams[0].second->level;
  wb.taps = SumTaps(beams, stride);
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

// The summed whole beams' colour for the slice at `pixel` (the padded
// offset of its first lane), added to acc: one vector load per tap and
// channel from the beams' level.
template <int W>
LGTSIM_INLINE void SeeWhole(const GatherContext& g, const WholeBeams& wb, int pixel,
                            typename Slice<W>::F acc[3]) {
  using V = Slice<W>;
  using F = typename V::F;
  if (wb.level < 0) return;
  const float* c0 = wb.level == 0 ? g.channel[0] + pixel : g.pyramid.color(wb.level).ptr<float>() + pixel;
  const size_t step = wb.level == 0 ? size_t(g.channel[1] - g.channel[0]) : g.level_floats;
  const float* c1 = wb.level == 0 ? g.channel[1] + pixel : c0 + step;
  const float* c2 = wb.level == 0 ? g.channel[2] + pixel : c0 + 2 * step;
  auto tap = [&](const BaseTap& t, F& r, F& gr, F& b) __attribute__((always_inline)) {
    const F w = F{} + t.w;
    r += w * V::Load(c0 + t.offset);
    gr += w * V::Load(c1 + t.offset);
    b += w * V::Load(c2 + t.offset);
  };
  F r = {}, gr = {}, b = {};
  SumKernel(wb.taps, tap, r, gr, b);
  acc[0] += r;
  acc[1] += gr;
  acc[2] += b;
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

template <int W>
LGTSIM_INLINE void GatherSlice(const GatherContext& g, int cx, int cy, int h, int k0, int k1,
                               UntouchedMemo& untouched, float* out) {
  using V = Slice<W>;
  using F = typename V::F;
  const PlanePyramid& pyr = g.pyramid;
  const int packet = (cy + pyr.pad()) * pyr.index().cols + cx + pyr.pad(), pixel = packet + h;
  const WholeBeams& wb = g.whole[k0 * pyr.plane_count() + k1];
  F acc[3] = {}, center[3];
  SeeWhole<W>(g, wb, pixel, acc);
  for (int ch = 0; ch < 3; ++ch) center[ch] = V::Load(g.channel[ch] + pixel);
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
        SeeLevel<W>(g, st, k0, k1, pixel, s);
    };
    for (int gi = g.rays.group_begin[r]; gi < g.rays.group_begin[r + 1]; ++gi) {
      const Step& st = g.steps[gi];
      if (st.last < k0) continue;                          // nearer than every plane in reach
      const bool whole = st.first <= k0 && st.last >= k1;  // every tap hits (a level kept per beam)
      if (!whole && st.last < k1 && untouched.Of(gi, [&] { return Untouched(g, st, packet); })) {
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
  for (int h = 0; h < kLanes; h += W) GatherSlice<W>(g, cx, cy, h, k0, k1, untouched, out);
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
  tbb::parallel_for(0, np * np, [&](int i) {
    if (used[i]) whole[i] = MakeWholeBeams(rays, steps, i / np, i % np, pyramid.index().cols);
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
      {pyramid.channel(0).ptr<float>(), pyramid.channel(1).ptr<float>(), pyramid.channel(2).ptr<float>()},
      pyramid.plane_map().total()};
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
