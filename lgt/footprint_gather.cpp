#include "lgt/footprint_gather.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <opencv2/imgproc.hpp>

#include <immintrin.h>
#include <algorithm>
#include <array>
#include <cmath>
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

// Ray r's plane groups: runs of consecutive planes of one pyramid level L over
// which every edge of its footprint box stays within merge_px 2^L (the span of
// each edge's positions); the group's box has the middle of each edge's span.
void GroupPlanes(FootprintRays& rays, int r, double merge_px) {
  const int np = rays.plane_count;
  const Footprint* f = &rays.footprint[size_t(r) * np];
  auto edges = [](const Footprint& b) {
    return std::array<double, 4>{b.ox - b.wx / 2.0, b.ox + b.wx / 2.0, b.oy - b.wy / 2.0, b.oy + b.wy / 2.0};
  };
  for (int k = 0; k < np;) {
    std::array<double, 4> lo = edges(f[k]), hi = lo;
    const double tolerance = std::ldexp(merge_px, f[k].level);
    int last = k;
    while (merge_px > 0 && last + 1 < np && f[last + 1].level == f[k].level) {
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
  }
  for (int r = 0; r < nr; ++r) {
    out.group_begin.push_back(static_cast<int>(out.groups.size()));
    GroupPlanes(out, r, merge_px);
  }
  out.group_begin.push_back(static_cast<int>(out.groups.size()));
  return out;
}

namespace {

// 2 x 2 box means, the last row/column repeated when a side is odd.
cv::Mat HalveBox(const cv::Mat& in) {
  const int W = (in.cols + 1) / 2, H = (in.rows + 1) / 2, ch = in.channels();
  cv::Mat out(H, W, in.type());
  tbb::parallel_for(0, H, [&](int y) {
    const float* r0 = in.ptr<float>(std::min(2 * y, in.rows - 1));
    const float* r1 = in.ptr<float>(std::min(2 * y + 1, in.rows - 1));
    float* o = out.ptr<float>(y);
    for (int x = 0; x < W; ++x) {
      const int x0 = 2 * x * ch, x1 = std::min(2 * x + 1, in.cols - 1) * ch;
      for (int c = 0; c < ch; ++c)
        o[x * ch + c] = 0.25f * (r0[x0 + c] + r0[x1 + c] + r1[x0 + c] + r1[x1 + c]);
    }
  });
  return out;
}

// Level 1 of plane k: the 2 x 2 means of [P <= k] and I [P <= k], taken
// straight from the pixels (the sums HalveBox would add, in its order, the
// last row/column repeated when a side is odd), without a full-size copy.
cv::Mat PlaneLevel1(const cv::Mat& color, const cv::Mat& index, int k) {
  const int W = (color.cols + 1) / 2, H = (color.rows + 1) / 2;
  cv::Mat out(H, W, CV_32FC4);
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
      o[4 * x] = 0.25f * (i00 + i01 + i10 + i11);
      for (int c = 0; c < 3; ++c)
        o[4 * x + 1 + c] = 0.25f * (i00 * c0[3 * xa + c] + i01 * c0[3 * xb + c] + i10 * c1[3 * xa + c] +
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
  cv::split(padded_color, channels_);
  planes_.assign(levels, std::vector<cv::Mat>(plane_count - 1));
  if (levels == 0) return;
  color_.push_back(HalveBox(padded_color));
  for (int L = 2; L <= levels; ++L) color_.push_back(HalveBox(color_.back()));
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
      level = L == 1 ? PlaneLevel1(padded_color, index_, k) : HalveBox(level);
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

struct Step {
  int first, last;  // the planes of the beam's group
  int level;
  float weight_sum;  // level 0: the taps' weights added in SeeBase's order (the A of a footprint wholly hit)
  std::vector<AxisWeights> x, y;  // level 0: one each; level L: 2^L phases
  PacketWeights packet;           // level L >= 1
};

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

Step MakeStep(const FootprintGroup& group) {
  const Footprint& f = group.footprint;
  Step s{group.first, group.last, f.level, 0.f, {}, {}, {}};
  if (f.level == 0) {
    s.x.push_back(TentWeights(f.ox, f.wx));
    s.y.push_back(TentWeights(f.oy, f.wy));
    for (int j = 0; j < 4; ++j)
      for (int i = 0; i < 4; ++i) {
        const float w = s.x[0].w[i] * s.y[0].w[j];
        if (w != 0 && s.y[0].w[j] != 0) s.weight_sum += w;
      }
    return s;
  }
  const int n = 1 << f.level;
  for (int phase = 0; phase < n; ++phase) {
    s.x.push_back(BoxWeights((phase + f.ox + 0.5) / n, f.wx / n));
    s.y.push_back(BoxWeights((phase + f.oy + 0.5) / n, f.wy / n));
  }
  s.packet = MakePacketWeights(s.x, f.level);
  return s;
}

// What a packet of adjacent pixels' footprints see on one plane group.
struct Seen {
  float a[kLanes], n[kLanes], c[3][kLanes], f[3][kLanes];
};

// A level-0 step's nonzero taps for the packet at padded (x0, y0): each
// tap's weight and the pyramid position of its first lane, in the order
// every level-0 kernel sums them (rows, then columns; the weights are the
// packet's, so every lane's access is contiguous). One home for the tap
// walk of SeeBase, SeeBaseWhole and their AVX-512 twins.
struct BaseTap {
  float w;
  int row, col;
};
struct BaseTaps {
  int n = 0;
  BaseTap tap[16];
};
BaseTaps TapsOf(const Step& st, int x0, int y0) {
  const AxisWeights& ax = st.x[0];
  const AxisWeights& ay = st.y[0];
  BaseTaps t;
  for (int j = 0; j < 4; ++j) {
    if (ay.w[j] == 0) continue;
    for (int i = 0; i < 4; ++i) {
      const float w = ax.w[i] * ay.w[j];
      if (w != 0) t.tap[t.n++] = {w, y0 + ay.j0 + j, x0 + ax.j0 + i};
    }
  }
  return t;
}

// Level 0, pixels x0 .. x0 + lanes - 1 of padded row y0 (the step's offsets
// not yet applied). A tap hits when its plane is in the group, is nearer
// when before it.
void SeeBase(const PlanePyramid& pyr, const Step& st, int x0, int y0, int lanes, Seen& s) {
  const BaseTaps taps = TapsOf(st, x0, y0);
  for (int t = 0; t < taps.n; ++t) {
    const auto [w, row, col] = taps.tap[t];
    const uint8_t* P = pyr.index().ptr<uint8_t>(row) + col;
    const float* R = pyr.channel(0).ptr<float>(row) + col;
    const float* G = pyr.channel(1).ptr<float>(row) + col;
    const float* B = pyr.channel(2).ptr<float>(row) + col;
    for (int l = 0; l < lanes; ++l) {
      const int p = P[l];
      const float hit = p >= st.first && p <= st.last ? w : 0.f, near = p < st.first ? w : 0.f;
      s.a[l] += hit;
      s.n[l] += near;
      s.c[0][l] += hit * R[l];
      s.c[1][l] += hit * G[l];
      s.c[2][l] += hit * B[l];
      s.f[0][l] += w * R[l];
      s.f[1][l] += w * G[l];
      s.f[2][l] += w * B[l];
    }
  }
}

// SeeBase for a group that holds every plane within the packet's reach: every
// tap hits, so A is the weights' sum, N is 0 and C is F, the same sums in the
// same order as SeeBase's (bit for bit), without reading the plane map.
void SeeBaseWhole(const PlanePyramid& pyr, const Step& st, int x0, int y0, int lanes, Seen& s) {
  const BaseTaps taps = TapsOf(st, x0, y0);
  for (int t = 0; t < taps.n; ++t) {
    const auto [w, row, col] = taps.tap[t];
    for (int ch = 0; ch < 3; ++ch) {
      const float* C = pyr.channel(ch).ptr<float>(row) + col;
      for (int l = 0; l < lanes; ++l) s.f[ch][l] += w * C[l];
    }
  }
  for (int l = 0; l < lanes; ++l) {
    s.a[l] = st.weight_sum;
    s.n[l] = 0;
    for (int ch = 0; ch < 3; ++ch) s.c[ch][l] = s.f[ch][l];
  }
}

// One texel row of level L as a group sees it: the cumulative means up to
// the group's last plane (1 and the mean colour for the farthest plane) and
// up to the plane before its first (0 for the nearest).
struct GroupRow {
  const float *last, *before, *color;  // CV_32FC4 rows (or null), CV_32FC3 row
  // Texel i: A = Q_last - Q_before, N = Q_before, C = S_last - S_before, F.
  void At(int i, float& a, float& n, float c[3], float f[3]) const {
    const float* col = color + 3 * i;
    const float q1 = last ? last[4 * i] : 1.f, q0 = before ? before[4 * i] : 0.f;
    a = q1 - q0;
    n = q0;
    for (int ch = 0; ch < 3; ++ch) {
      const float s1 = last ? last[4 * i + 1 + ch] : col[ch], s0 = before ? before[4 * i + 1 + ch] : 0.f;
      c[ch] = s1 - s0;
      f[ch] = col[ch];
    }
  }
};
GroupRow RowOf(const PlanePyramid& pyr, const Step& st, int ty, int tx) {
  const int L = st.level;
  const bool farthest = st.last == pyr.plane_count() - 1;
  return {farthest ? nullptr : pyr.plane(L, st.last).ptr<float>(ty) + 4 * tx,
          st.first == 0 ? nullptr : pyr.plane(L, st.first - 1).ptr<float>(ty) + 4 * tx,
          pyr.color(L).ptr<float>(ty) + 3 * tx};
}

// Level L >= 1: each lane looks up its own phase's weights.
void SeeLevel(const PlanePyramid& pyr, const Step& st, int x0, int y0, int lanes, Seen& s) {
  const int L = st.level, mask = (1 << L) - 1;
  const AxisWeights& ay = st.y[y0 & mask];
  const int ty = (y0 >> L) + ay.j0;
  for (int l = 0; l < lanes; ++l) {
    const int x = x0 + l;
    const AxisWeights& ax = st.x[x & mask];
    const int tx = (x >> L) + ax.j0;
    float a = 0, n = 0, c[3] = {0, 0, 0}, f[3] = {0, 0, 0};
    for (int j = 0; j < 4; ++j) {
      if (ay.w[j] == 0) continue;
      const GroupRow row = RowOf(pyr, st, ty + j, tx);
      for (int i = 0; i < 4; ++i) {
        const float w = ax.w[i] * ay.w[j];
        if (w == 0) continue;
        float ta, tn, tc[3], tf[3];
        row.At(i, ta, tn, tc, tf);
        a += w * ta;
        n += w * tn;
        for (int ch = 0; ch < 3; ++ch) {
          c[ch] += w * tc[ch];
          f[ch] += w * tf[ch];
        }
      }
    }
    s.a[l] = a;
    s.n[l] = n;
    for (int ch = 0; ch < 3; ++ch) {
      s.c[ch][l] = c[ch];
      s.f[ch][l] = f[ch];
    }
  }
}

// SeeLevel for a group that holds every plane within the packet's reach:
// each texel's cumulative means are then exactly 1 and 0 before and the mean
// colour, so A is the weights' sum, N is 0 and C is F, bit for bit as
// SeeLevel adds them, without reading the plane pyramid.
void SeeLevelWhole(const PlanePyramid& pyr, const Step& st, int x0, int y0, int lanes, Seen& s) {
  const int L = st.level, mask = (1 << L) - 1;
  const AxisWeights& ay = st.y[y0 & mask];
  const int ty = (y0 >> L) + ay.j0;
  for (int l = 0; l < lanes; ++l) {
    const int x = x0 + l;
    const AxisWeights& ax = st.x[x & mask];
    const int tx = (x >> L) + ax.j0;
    float a = 0, f[3] = {0, 0, 0};
    for (int j = 0; j < 4; ++j) {
      if (ay.w[j] == 0) continue;
      const float* col = pyr.color(L).ptr<float>(ty + j) + 3 * tx;
      for (int i = 0; i < 4; ++i) {
        const float w = ax.w[i] * ay.w[j];
        if (w == 0) continue;
        a += w;
        for (int ch = 0; ch < 3; ++ch) f[ch] += w * col[3 * i + ch];
      }
    }
    s.a[l] = a;
    s.n[l] = 0;
    for (int ch = 0; ch < 3; ++ch) s.c[ch][l] = s.f[ch][l] = f[ch];
  }
}

// True when no footprint of the packet meets the group or a nearer plane
// (every tap of every lane is on a farther plane): the step then adds exact
// zeros and leaves t as it is, so it is skipped, and its mean colour (the next
// step's parent) is only computed if a later step needs it. Claiming a touch
// that is not there costs a step but changes nothing.
bool Untouched(const PlanePyramid& pyr, const Step& st, int x0, int y0, int lanes) {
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
      for (int x = i0; x < i1 + lanes; ++x) lo = std::min(lo, P[x]);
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
    const float* q = pyr.plane(L, st.last).ptr<float>(ty + j) + 4 * tx;
    for (int i = 0; i < st.packet.texels[p]; ++i)
      if (q[4 * i] > 0) return false;
  }
  return true;
}

struct GatherContext {
  const FootprintRays& rays;
  const PlanePyramid& pyramid;
  const std::vector<Step>& steps;  // like rays.groups
  const cv::Mat& first_plane;      // CV_8UC1, unpadded: the nearest plane within reach of each pixel
  const cv::Mat& last_plane;       // CV_8UC1, unpadded: the farthest
};

// A packet of `lanes` adjacent output pixels (cx .. cx + lanes - 1, cy): every
// beam, group after group, until all of the packet's beams are spent. Each lane
// adds the same terms in the same order whatever packet it is in, so crops
// and thread counts do not change a pixel.
void GatherPacket(const GatherContext& g, int cx, int cy, int lanes, float* out) {
  const PlanePyramid& pyr = g.pyramid;
  const int pad = pyr.pad(), x0 = cx + pad, y0 = cy + pad;
  const uint8_t* first = g.first_plane.ptr<uint8_t>(cy) + cx;
  const int k0 = *std::min_element(first, first + lanes);
  const uint8_t* farthest = g.last_plane.ptr<uint8_t>(cy) + cx;
  const int k1 = *std::max_element(farthest, farthest + lanes);
  float acc[3][kLanes] = {};
  for (int r = 0; r < g.rays.ray_count(); ++r) {
    const float weight = g.rays.weight[r];
    float t[kLanes], parent[3][kLanes];
    for (int l = 0; l < lanes; ++l) {
      t[l] = 1;
      for (int ch = 0; ch < 3; ++ch) parent[ch][l] = pyr.channel(ch).ptr<float>(y0)[x0 + l];
    }
    int pending = -1;  // a skipped group whose mean colour is the parent, not yet computed
    auto see = [&](int gi, Seen& s) {
      const Step& st = g.steps[gi];
      const bool whole = st.first <= k0 && st.last >= k1;  // every tap hits
      if (st.level == 0)
        (whole ? SeeBaseWhole : SeeBase)(pyr, st, x0, y0, lanes, s);
      else
        (whole ? SeeLevelWhole : SeeLevel)(pyr, st, x0, y0, lanes, s);
    };
    for (int gi = g.rays.group_begin[r]; gi < g.rays.group_begin[r + 1]; ++gi) {
      if (g.steps[gi].last < k0) continue;  // nearer than every plane in reach
      if (g.steps[gi].last < k1 && Untouched(pyr, g.steps[gi], x0, y0, lanes)) {
        pending = gi;
        continue;
      }
      Seen s{};
      see(gi, s);
      if (pending >= 0 && *std::max_element(s.n, s.n + lanes) > 0) {
        Seen p{};
        see(pending, p);
        for (int l = 0; l < lanes; ++l)
          for (int ch = 0; ch < 3; ++ch) parent[ch][l] = p.f[ch][l];
      }
      pending = -1;
      bool going = false;
      for (int l = 0; l < lanes; ++l) {
        const float wt = weight * t[l];
        for (int ch = 0; ch < 3; ++ch) {
          acc[ch][l] += wt * (s.c[ch][l] + s.n[l] * parent[ch][l]);
          parent[ch][l] = s.f[ch][l];
        }
        const float next = t[l] * std::max(0.f, 1.f - s.a[l] - s.n[l]);
        t[l] = next > 1e-7f ? next : 0.f;  // a spent beam adds exact zeros from here on
        going |= t[l] > 0;
      }
      if (!going) break;
    }
  }
  for (int l = 0; l < lanes; ++l)
    for (int ch = 0; ch < 3; ++ch) out[3 * l + ch] = acc[ch][l];
}

// The same packet with AVX-512 (F, BW, VL): one lane per pixel in one
// register, the same operations in the same order (no FMA contraction), so
// the result is bit-identical to GatherPacket's.
#define LGTSIM_AVX512 __attribute__((target("avx512f,avx512bw,avx512vl,avx512dq")))
struct SeenV {
  __m512 a, n, c[3], f[3];
};

LGTSIM_AVX512 void SeeBaseV(const PlanePyramid& pyr, const Step& st, int x0, int y0, __mmask16 m, SeenV& s) {
  const __m512i first = _mm512_set1_epi32(st.first), last = _mm512_set1_epi32(st.last);
  const BaseTaps taps = TapsOf(st, x0, y0);
  for (int t = 0; t < taps.n; ++t) {
    const auto [w, row, col] = taps.tap[t];
    const __m512 wv = _mm512_set1_ps(w);
    const __m512i p = _mm512_cvtepu8_epi32(_mm_maskz_loadu_epi8(m, pyr.index().ptr<uint8_t>(row) + col));
    const __mmask16 near = _mm512_cmplt_epi32_mask(p, first);
    const __mmask16 hit = _mm512_mask_cmple_epi32_mask(static_cast<__mmask16>(~near), p, last);
    s.a = _mm512_mask_add_ps(s.a, hit, s.a, wv);
    s.n = _mm512_mask_add_ps(s.n, near, s.n, wv);
    for (int ch = 0; ch < 3; ++ch) {
      const __m512 wc = _mm512_mul_ps(wv, _mm512_maskz_loadu_ps(m, pyr.channel(ch).ptr<float>(row) + col));
      s.c[ch] = _mm512_mask_add_ps(s.c[ch], hit, s.c[ch], wc);
      s.f[ch] = _mm512_add_ps(s.f[ch], wc);
    }
  }
}

// SeeBaseWhole's AVX-512 twin.
LGTSIM_AVX512 void SeeBaseWholeV(const PlanePyramid& pyr, const Step& st, int x0, int y0, __mmask16 m,
                                 SeenV& s) {
  const BaseTaps taps = TapsOf(st, x0, y0);
  for (int t = 0; t < taps.n; ++t) {
    const auto [w, row, col] = taps.tap[t];
    const __m512 wv = _mm512_set1_ps(w);
    for (int ch = 0; ch < 3; ++ch)
      s.f[ch] = _mm512_add_ps(
          s.f[ch], _mm512_mul_ps(wv, _mm512_maskz_loadu_ps(m, pyr.channel(ch).ptr<float>(row) + col)));
  }
  s.a = _mm512_set1_ps(st.weight_sum);
  for (int ch = 0; ch < 3; ++ch) s.c[ch] = s.f[ch];
}

// Level L >= 1: each texel the packet touches is read once and spread over
// the lanes with their weights (PacketWeights); a lane's terms come in the
// same order as in SeeLevel, and zero weights add exact zeros.
LGTSIM_AVX512 void SeeLevelV(const PlanePyramid& pyr, const Step& st, int x0, int y0, SeenV& s) {
  const int L = st.level, mask = (1 << L) - 1, p = x0 & mask;
  const AxisWeights& ay = st.y[y0 & mask];
  const int ty = (y0 >> L) + ay.j0, tx = (x0 >> L) + st.packet.first[p], texels = st.packet.texels[p];
  const float* wx = st.packet.lanes[p].data();
  for (int j = 0; j < 4; ++j) {
    if (ay.w[j] == 0) continue;
    const __m512 wy = _mm512_set1_ps(ay.w[j]);
    const GroupRow row = RowOf(pyr, st, ty + j, tx);
    for (int i = 0; i < texels; ++i) {
      const __m512 w = _mm512_mul_ps(_mm512_loadu_ps(wx + i * kLanes), wy);
      float ta, tn, tc[3], tf[3];
      row.At(i, ta, tn, tc, tf);
      s.a = _mm512_add_ps(s.a, _mm512_mul_ps(w, _mm512_set1_ps(ta)));
      s.n = _mm512_add_ps(s.n, _mm512_mul_ps(w, _mm512_set1_ps(tn)));
      for (int ch = 0; ch < 3; ++ch) {
        s.c[ch] = _mm512_add_ps(s.c[ch], _mm512_mul_ps(w, _mm512_set1_ps(tc[ch])));
        s.f[ch] = _mm512_add_ps(s.f[ch], _mm512_mul_ps(w, _mm512_set1_ps(tf[ch])));
      }
    }
  }
}

// SeeLevelWhole's AVX-512 twin.
LGTSIM_AVX512 void SeeLevelWholeV(const PlanePyramid& pyr, const Step& st, int x0, int y0, SeenV& s) {
  const int L = st.level, mask = (1 << L) - 1, p = x0 & mask;
  const AxisWeights& ay = st.y[y0 & mask];
  const int ty = (y0 >> L) + ay.j0, tx = (x0 >> L) + st.packet.first[p], texels = st.packet.texels[p];
  const float* wx = st.packet.lanes[p].data();
  for (int j = 0; j < 4; ++j) {
    if (ay.w[j] == 0) continue;
    const __m512 wy = _mm512_set1_ps(ay.w[j]);
    const float* col = pyr.color(L).ptr<float>(ty + j) + 3 * tx;
    for (int i = 0; i < texels; ++i) {
      const __m512 w = _mm512_mul_ps(_mm512_loadu_ps(wx + i * kLanes), wy);
      s.a = _mm512_add_ps(s.a, w);
      for (int ch = 0; ch < 3; ++ch)
        s.f[ch] = _mm512_add_ps(s.f[ch], _mm512_mul_ps(w, _mm512_set1_ps(col[3 * i + ch])));
    }
  }
  for (int ch = 0; ch < 3; ++ch) s.c[ch] = s.f[ch];
}

LGTSIM_AVX512 void GatherPacketV(const GatherContext& g, int cx, int cy, int lanes, float* out) {
  const PlanePyramid& pyr = g.pyramid;
  const int pad = pyr.pad(), x0 = cx + pad, y0 = cy + pad;
  const __mmask16 m = static_cast<__mmask16>((1u << lanes) - 1);
  const uint8_t* first = g.first_plane.ptr<uint8_t>(cy) + cx;
  const int k0 = *std::min_element(first, first + lanes);
  const uint8_t* farthest = g.last_plane.ptr<uint8_t>(cy) + cx;
  const int k1 = *std::max_element(farthest, farthest + lanes);
  const __m512 zero = _mm512_setzero_ps(), one = _mm512_set1_ps(1.f), eps = _mm512_set1_ps(1e-7f);
  __m512 acc[3] = {zero, zero, zero}, center[3];
  for (int ch = 0; ch < 3; ++ch) center[ch] = _mm512_maskz_loadu_ps(m, pyr.channel(ch).ptr<float>(y0) + x0);
  for (int r = 0; r < g.rays.ray_count(); ++r) {
    const __m512 weight = _mm512_set1_ps(g.rays.weight[r]);
    __m512 t = one, parent[3] = {center[0], center[1], center[2]};
    int pending = -1;  // as in GatherPacket
    auto see = [&](int gi, SeenV& s) {
      const Step& st = g.steps[gi];
      s = SeenV{zero, zero, {zero, zero, zero}, {zero, zero, zero}};
      const bool whole = st.first <= k0 && st.last >= k1;  // every tap hits
      if (st.level == 0)
        (whole ? SeeBaseWholeV : SeeBaseV)(pyr, st, x0, y0, m, s);
      else
        (whole ? SeeLevelWholeV : SeeLevelV)(pyr, st, x0, y0, s);
    };
    for (int gi = g.rays.group_begin[r]; gi < g.rays.group_begin[r + 1]; ++gi) {
      if (g.steps[gi].last < k0) continue;
      if (g.steps[gi].last < k1 && Untouched(pyr, g.steps[gi], x0, y0, lanes)) {
        pending = gi;
        continue;
      }
      SeenV s;
      see(gi, s);
      if (pending >= 0 && _mm512_mask_cmp_ps_mask(m, s.n, zero, _CMP_GT_OQ) != 0) {
        SeenV p;
        see(pending, p);
        for (int ch = 0; ch < 3; ++ch) parent[ch] = p.f[ch];
      }
      pending = -1;
      const __m512 wt = _mm512_mul_ps(weight, t);
      for (int ch = 0; ch < 3; ++ch) {
        acc[ch] =
            _mm512_add_ps(acc[ch], _mm512_mul_ps(wt, _mm512_add_ps(s.c[ch], _mm512_mul_ps(s.n, parent[ch]))));
        parent[ch] = s.f[ch];
      }
      const __m512 next = _mm512_mul_ps(t, _mm512_max_ps(zero, _mm512_sub_ps(_mm512_sub_ps(one, s.a), s.n)));
      const __mmask16 live = _mm512_mask_cmp_ps_mask(m, next, eps, _CMP_GT_OQ);
      t = _mm512_maskz_mov_ps(live, next);
      if (live == 0) break;
    }
  }
  alignas(64) float a[3][kLanes];
  for (int ch = 0; ch < 3; ++ch) _mm512_store_ps(a[ch], acc[ch]);
  for (int l = 0; l < lanes; ++l)
    for (int ch = 0; ch < 3; ++ch) out[3 * l + ch] = a[ch][l];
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
  for (const FootprintGroup& group : rays.groups) steps.push_back(MakeStep(group));
  const GatherContext g{rays, pyramid, steps, first_plane, last_plane};
  cv::Mat out(window.size(), CV_32FC3);
  tbb::parallel_for(tbb::blocked_range<int>(0, window.height), [&](const tbb::blocked_range<int>& rows) {
    for (int y = rows.begin(); y < rows.end(); ++y) {
      float* o = out.ptr<float>(y);
      for (int x = 0; x < window.width; x += kLanes) {
        const int lanes = std::min(kLanes, window.width - x);
        if (kernel == FootprintKernel::kAvx512)
          GatherPacketV(g, window.x + x, window.y + y, lanes, o + 3 * x);
        else
          GatherPacket(g, window.x + x, window.y + y, lanes, o + 3 * x);
      }
    }
  });
  return out;
}

}  // namespace lgtsim
