// The footprint gather's kernels (GatherFootprints): per pixel, every beam
// walks its plane groups near to far, reading the plane map and colour (level
// 0) or the pyramid's box levels through its taps, and adds what it sees by
// the light-gathering rule until its transmission is spent. Pixels go in
// packets of 16 in SIMD lanes (GCC vector extensions, portable or AVX-512,
// bit-identical).
//
// The words: a beam is one pupil cell's ray; its step on a plane group is
// the group's taps (weight and offset of each sample its footprint box
// reads, the same from every pixel). A packet's reach holds the planes k0 ..
// k1 (the nearest and farthest within the rays' reach_px of its pixels). A
// tap hits when its plane is in the group and is nearer when before it; the
// group sums are A (the hit fraction), N (the nearer fraction), C (the hit
// colour) and F (the footprint's mean colour, the next group's parent), and
// t is the beam's transmission (1 at the pupil).
// A beam is wholly hit when its group holding k0 also holds k1: all of it
// lands there, so the wholly hit beams of a packet are summed into one
// kernel (SummedHitBeams) read once. A group is skipped for a packet when
// all its taps lie on farther planes (AllTapsFarther).
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <utility>
#include <vector>

#include "core/error.h"
#include "lgt/footprint_gather.h"
#include "lgt/footprint_weights.h"

namespace lgtsim {

using footprint::AxisWeights;
using footprint::TentWeights;

namespace {

// One beam's step on one plane group, the same for every pixel: its taps,
// each a weight and an offset in the padded images (row-major, `stride`
// floats a row) from the pixel, in the order every sum takes them (rows,
// then columns). On level L the samples are the level's box means 2^L px
// apart, whose centres lie half a pixel up and left of their pixel.
constexpr int kLanes = 16;

struct Tap {
  float w;
  int offset;
};
struct Taps {
  int n = 0;
  Tap tap[16];
};
Taps TapsOf(const AxisWeights& ax, const AxisWeights& ay, int stride, int spacing) {
  Taps t;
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
  Taps taps;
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
  struct GroupSums {
    F a, n, c[3], f[3];
  };
};

struct SummedHitBeams;
struct GatherContext {
  const FootprintRays& rays;
  const PlanePyramid& pyramid;
  const std::vector<Step>& steps;             // like rays.groups
  const std::vector<SummedHitBeams>& summed;  // [k0 * plane_count + k1], built for the pairs in the window
  const cv::Mat& first_plane;  // CV_8UC1, unpadded: the nearest plane within reach of each pixel
  const cv::Mat& last_plane;   // CV_8UC1, unpadded: the farthest
  const float* plane;          // the padded level-0 plane map (as floats) and colour channels, continuous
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
LGTSIM_INLINE void SumPixelTaps(const GatherContext& g, const Step& st, int pixel,
                                typename Slice<W>::GroupSums& s) {
  using V = Slice<W>;
  using F = typename V::F;
  const F first = F{} + float(st.first), last = F{} + float(st.last);
  for (int t = 0; t < st.taps.n; ++t) {
    const Tap tap = st.taps.tap[t];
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
LGTSIM_INLINE void SumPixelGroup(const GatherContext& g, const Step& st, int k0, int k1, int pixel,
                                 typename Slice<W>::GroupSums& s) {
  const bool before = st.first > k0, beyond = st.last < k1;
  if (before && beyond)
    SumPixelTaps<W, true, true>(g, st, pixel, s);
  else if (before)
    SumPixelTaps<W, true, false>(g, st, pixel, s);
  else if (beyond)
    SumPixelTaps<W, false, true>(g, st, pixel, s);
  else
    SumPixelTaps<W, false, false>(g, st, pixel, s);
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
LGTSIM_INLINE void SumBoxGroup(const GatherContext& g, const Step& st, int k0, int k1, int pixel,
                               typename Slice<W>::GroupSums& s) {
  using V = Slice<W>;
  using F = typename V::F;
  const PlanePyramid& pyr = g.pyramid;
  const size_t plane = g.level_floats;
  const float* color = pyr.color(st.level).ptr<float>() + pixel;
  const float* last = st.last >= k1 ? nullptr : pyr.plane(st.level, st.last).ptr<float>() + pixel;
  const float* before = st.first <= k0 ? nullptr : pyr.plane(st.level, st.first - 1).ptr<float>() + pixel;
  F q1 = {}, q0 = {}, s1[3] = {}, s0[3] = {};
  for (int t = 0; t < st.taps.n; ++t) {
    const Tap tap = st.taps.tap[t];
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
bool AllTapsFarther(const GatherContext& g, const Step& st, int pixel) {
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
struct SummedHitBeams {
  int level = -1;         // -1: no beam summed
  std::vector<int> rest;  // the beams not summed
  std::vector<Tap> taps;  // one weight for every lane
};

// Ray r's group holding plane k (a ray's groups cover every plane).
int GroupHolding(const FootprintRays& rays, int r, int k) {
  int gi = rays.group_begin[r];
  while (rays.groups[gi].last < k) ++gi;
  return gi;
}

// The summed kernel of `beams` (weight, step; one level): accumulated in
// double on a dense box of samples, then its nonzero taps in row-major order.
std::vector<Tap> SumTaps(const std::vector<std::pair<float, const Step*>>& beams, int stride) {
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
  std::vector<Tap> taps;
  for (int j = 0; j < rows; ++j)
    for (int i = 0; i < cols; ++i)
      if (const double v = k[size_t(j) * cols + i]; v != 0)
        taps.push_back({float(v), ((y0 + j) * stride + x0 + i) * spacing});
  return taps;
}

SummedHitBeams SumHitBeams(const FootprintRays& rays, const std::vector<Step>& steps, int k0, int k1,
                           int stride) {
  SummedHitBeams wb;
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
template <class F, class T, class AddTap>
LGTSIM_INLINE void SumKernel(const std::vector<T>& taps, AddTap tap, F& r, F& g, F& b) {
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

// The summed wholly hit beams' colour for the slice at `pixel` (the padded
// offset of its first lane), added to acc: one vector load per tap and
// channel from the beams' level.
template <int W>
LGTSIM_INLINE void AddSummedHitBeams(const GatherContext& g, const SummedHitBeams& wb, int pixel,
                                     typename Slice<W>::F acc[3]) {
  using V = Slice<W>;
  using F = typename V::F;
  if (wb.level < 0) return;
  const float* c0 = wb.level == 0 ? g.channel[0] + pixel : g.pyramid.color(wb.level).ptr<float>() + pixel;
  const size_t step = wb.level == 0 ? size_t(g.channel[1] - g.channel[0]) : g.level_floats;
  const float* c1 = wb.level == 0 ? g.channel[1] + pixel : c0 + step;
  const float* c2 = wb.level == 0 ? g.channel[2] + pixel : c0 + 2 * step;
  auto tap = [&](const Tap& t, F& r, F& gr, F& b) __attribute__((always_inline)) {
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
// (cx, cy), whose planes within reach are k0 .. k1: the summed wholly hit beams,
// then every other beam, group after group, until all of the slice's beams
// are spent. Lanes outside the image are computed and dropped. Packets
// start at multiples of kLanes whatever the window, so a pixel's sums are
// the same in any crop and with any thread count and vector width.
// AllTapsFarther for the packet, once per group whatever the slices.
struct AllTapsFartherMemo {
  std::vector<int8_t> known;  // per group: -1 not yet asked, else the answer
  template <class Ask>
  bool Of(int gi, Ask ask) {
    if (known[gi] < 0) known[gi] = ask() ? 1 : 0;
    return known[gi] == 1;
  }
};

template <int W>
LGTSIM_INLINE void GatherSlice(const GatherContext& g, int cx, int cy, int h, int k0, int k1,
                               AllTapsFartherMemo& all_farther, float* out) {
  using V = Slice<W>;
  using F = typename V::F;
  const PlanePyramid& pyr = g.pyramid;
  const int packet = (cy + pyr.pad()) * pyr.index().cols + cx + pyr.pad(), pixel = packet + h;
  const SummedHitBeams& wb = g.summed[k0 * pyr.plane_count() + k1];
  F acc[3] = {}, center[3];
  AddSummedHitBeams<W>(g, wb, pixel, acc);
  for (int ch = 0; ch < 3; ++ch) center[ch] = V::Load(g.channel[ch] + pixel);
  const F zero = {}, one = zero + 1.f, eps = zero + 1e-7f;
  for (const int r : wb.rest) {
    const float weight = g.rays.weight[r];
    F t = one, parent[3] = {center[0], center[1], center[2]};
    int pending = -1;  // a skipped group whose mean colour is the parent, not yet computed
    auto see = [&](int gi, typename V::GroupSums& s) __attribute__((always_inline)) {
      const Step& st = g.steps[gi];
      s = typename V::GroupSums{};
      if (st.level == 0)
        SumPixelGroup<W>(g, st, k0, k1, pixel, s);
      else
        SumBoxGroup<W>(g, st, k0, k1, pixel, s);
    };
    for (int gi = g.rays.group_begin[r]; gi < g.rays.group_begin[r + 1]; ++gi) {
      const Step& st = g.steps[gi];
      if (st.last < k0) continue;                          // nearer than every plane in reach
      const bool whole = st.first <= k0 && st.last >= k1;  // every tap hits (a level kept per beam)
      if (!whole && st.last < k1 && all_farther.Of(gi, [&] { return AllTapsFarther(g, st, packet); })) {
        pending = gi;
        continue;
      }
      typename V::GroupSums s;
      see(gi, s);
      if (pending >= 0 && V::Any(s.n > zero)) {
        typename V::GroupSums q;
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
  thread_local AllTapsFartherMemo all_farther;
  all_farther.known.assign(g.steps.size(), -1);
  for (int h = 0; h < kLanes; h += W) GatherSlice<W>(g, cx, cy, h, k0, k1, all_farther, out);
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
  std::vector<SummedHitBeams> summed(size_t(np) * np);
  tbb::parallel_for(0, np * np, [&](int i) {
    if (used[i]) summed[i] = SumHitBeams(rays, steps, i / np, i % np, pyramid.index().cols);
  });
  for (int ch = 0; ch < 3; ++ch)
    Require(pyramid.channel(ch).isContinuous() && pyramid.plane_map().isContinuous(),
            "the pyramid's level 0 is not continuous");
  const GatherContext g{
      rays,
      pyramid,
      steps,
      summed,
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