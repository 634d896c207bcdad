// The footprint gather's plane pyramid (PlanePyramid): the plane stack
// padded by the border rule, and its box levels, the means over 2^L x 2^L
// pixels of each plane's cumulative coverage and colour, not decimated, so
// that a footprint of any size is two lookups per tap. Eye-independent:
// built once per scene, stack and border, and only for the (level, plane)
// pairs the rays' groups read (PyramidPlanesFor).
#include <tbb/parallel_for.h>

#include <opencv2/core.hpp>

#include <algorithm>
#include <vector>

#include "core/error.h"
#include "lgt/footprint_gather.h"

namespace lgtsim {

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

}  // namespace lgtsim
