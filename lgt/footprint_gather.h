// The footprint gather: lgtsim's default method, the light-gathering rule
// at any blur for a bounded cost (docs/model-choices.md, "Footprint gather").
//
// The pupil is cut into the cells of a square lattice (pitch 1/n of the
// pupil radius, in the display frame); each cell is one ray, weighted by the
// cell's area inside the pupil disc, so the weights integrate the disc
// exactly up to the cells the rim cuts. At the plane of dioptric distance D_k
// a cell's rays cover a footprint around the ray's (fractional, unrounded)
// offset; the footprint is approximated by an axis-aligned box of the cell's
// extent, and the plane images are box-filtered over it: by linear
// interpolation of the pixels for footprints under 2 px, and above that of
// the box means of the plane stack at the level whose boxes are 1/2 to 1 of
// the footprint, sampled 2^L px apart from each pixel (the levels are not
// decimated, so the image is shift-invariant).
// A ray becomes a beam with a transmission t (1 at the pupil). At plane k the
// filtered footprint has a fraction A on plane k (hit), N on nearer planes
// (the optics model's disocclusion: the parent footprint's mean colour), and
// the rest on farther planes, through which the beam goes on:
//   out += w t (C_k + N F_{k-1}),  t *= 1 - A - N,
// with C_k the footprint's mean of I [plane == k] and F_{k-1} the mean colour
// of the beam's footprint on plane k-1 (I(c) at the root). When footprints
// shrink to points this is the tree's rule on a continuous pupil: the limit
// the stratified ray tracer converges to. Consecutive planes through which a
// beam's footprint moves by less than a fraction of its texel (kPlaneMergePx)
// form one group that the beam sees as one plane: hit if a tap's plane is in
// the group, nearer if before it (`trace --plane-merge` traces that model).
// The cost per pixel is rays x groups visited, independent of the blur once
// the lattice is capped (ChooseLattice). The beams a packet of 16 pixels sees
// wholly hit (their group holds every plane within the packet's reach) are
// summed into one kernel, so they cost one read of the colour per tap of
// the kernel, not per beam.
// The stages, one file each: the pupil lattice (footprint_lattice.cpp), the
// rays and their plane groups (footprint_rays.cpp), the box-level pyramid
// (footprint_pyramid.cpp) and the packet kernels (footprint_kernels.cpp,
// whose opening comment gives the gather's words: beam, step, tap, packet,
// reach, wholly hit).
#pragma once
#include <opencv2/core.hpp>
#include <vector>

#include "core/eye.h"
#include "core/planes.h"

namespace lgtsim {

enum class BorderRule { kClamp, kMirror };

// One pupil cell, clipped to the unit disc (display frame): the centre and
// size of the bounding box of its part inside the disc, and its weight (that
// part's area over the disc's; the weights sum to 1).
struct PupilCell {
  double x, y, width, height, weight;
};
// The cells of the lattice of radius n (pitch 1/n) that overlap the unit disc.
std::vector<PupilCell> PupilCells(int radius_steps);

// Lattice radius for the footprint gather: cells at most `spacing_px` apart at
// the largest blur `max_blur_px`, between `min_radius` and `max_radius`
// (the cap is what bounds the cost at large blur).
int ChooseLattice(double max_blur_px, double spacing_px = 2.0, int min_radius = 3, int max_radius = 4);
// The lattice for an eye with higher-order aberrations: its rays' Jacobian
// varies across a cell, which one box per cell follows only for small cells
// (16: moments within 3 % of prysm's for coma, trefoil, spherical
// aberration, tests/hoa_test.cpp; 4 left 10-20 %, 10-12 up to 6 %).
inline constexpr int kHigherOrderLattice = 16;

// One beam's footprint on one plane: centre offset (columns right, rows down),
// box size (pixels) and the pyramid level it is filtered at.
struct Footprint {
  float ox, oy, wx, wy;
  int level;
};

// Consecutive planes first .. last through which one beam's footprint moves
// (and grows) by at most the merge tolerance: the beam sees them as one plane
// at `footprint`, the middle of the planes' boxes (docs/model-choices.md,
// "plane groups").
struct FootprintGroup {
  int first, last;
  Footprint footprint;
};

// The default merge tolerance (pixels): the most any edge of a beam's
// footprint moves across the planes of one group at pyramid level 0; at level
// L it is 2^L times this (a fixed fraction of the texel).
inline constexpr double kPlaneMergePx = 0.5;
// A plane whose every footprint lies within a disc of this diameter (pixels)
// about the pixel is in focus: it is never merged with another plane.
inline constexpr double kInFocusPx = 0.1;

struct FootprintRays {
  int radius_steps = 0;
  int plane_count = 0;
  double merge_px = 0;  // 0: every plane its own group
  // Per plane (empty when merge_px is 0): merge_px 2^floor(log2 w), w the
  // plane's widest footprint, and at least merge_px / 8; a group's planes
  // share one tolerance.
  std::vector<double> merge_tolerance;
  std::vector<float> weight;           // per ray
  std::vector<Footprint> footprint;    // ray-major: footprint[r * plane_count + k]
  std::vector<FootprintGroup> groups;  // ray r's are groups[group_begin[r]] .. groups[group_begin[r + 1] - 1]
  std::vector<int> group_begin;        // ray_count() + 1 entries
  // Per plane, the spread match applied to the beams' offsets and widths
  // (docs/model-choices.md; the identity at large blurs): what
  // `trace --match-spread` reads its crossings by (TraceSettings::crossing_scale).
  std::vector<CrossingScale> crossing_scale;
  int ray_count() const { return static_cast<int>(weight.size()); }
  int max_level() const;
  // How far from a pixel (pixels, either axis) a footprint reaches: the band
  // at the image border whose pixels depend on the border rule.
  int reach_px() const;
};

// `merge_px`: the plane groups' tolerance (0: no merging, every plane is its
// own group, the rule of lgtsim 0.x; the default kPlaneMergePx).
FootprintRays MakeFootprintRays(const Eye& eye, int radius_steps, const DepthPlanes& planes, double focal_px,
                                double merge_px = kPlaneMergePx);

// The plane stack as the footprint gather reads it, padded by `pad` pixels
// on every side by the border rule: the plane map (bytes, and floats for the
// kernel's vector loads) and the colour channels (level 0), and box levels:
// for each level L >= 1, at every padded pixel, the means over its 2^L x 2^L
// box of [plane <= k] and I [plane <= k] for each plane k below the farthest
// (cumulative, so a group of planes first .. last is two lookups), and of I.
// The levels are not decimated, so a footprint reads the same offsets from
// every pixel and the image moves with its input. Eye-independent: built
// once per scene, plane stack and border (a pad of at least
// FootprintPad(rays)). Only the (level, plane) pairs in `wanted` are built
// (wanted[L - 1][k]; empty: all), as a beam's group reads the planes before
// its first and at its last plane only (PyramidPlanesFor).
using PyramidPlanes = std::vector<std::vector<bool>>;
class PlanePyramid {
 public:
  PlanePyramid(const cv::Mat& color, const PlaneStack& stack, int levels, int pad,
               BorderRule border = BorderRule::kClamp, const PyramidPlanes& wanted = {});
  int levels() const { return static_cast<int>(color_.size()); }
  int plane_count() const { return plane_count_; }
  int pad() const { return pad_; }
  BorderRule border() const { return border_; }
  cv::Size size() const { return size_; }                  // the unpadded image
  const cv::Mat& index() const { return index_; }          // CV_8UC1, padded
  const cv::Mat& plane_map() const { return plane_map_; }  // the same as CV_32FC1 (one vector load per tap)
  const cv::Mat& channel(int c) const { return channels_[c]; }  // CV_32FC1 R, G, B, padded
  // Level L >= 1, one continuous CV_32FC1 Mat of the channels one under the
  // other, each the padded image's size (the mean over the box of pixels
  // p - 2^(L-1) .. p + 2^(L-1) - 1 at pixel p): Q, S r, S g, S b of
  // [plane <= k], k < plane_count() - 1; r, g, b of the mean colour.
  const cv::Mat& plane(int level, int k) const { return planes_[level - 1][k]; }
  bool has(int level, int k) const { return !planes_[level - 1][k].empty(); }
  // Whether every pair in `wanted` is built; the built pairs (for a rebuild).
  bool Covers(const PyramidPlanes& wanted) const;
  PyramidPlanes built() const;
  const cv::Mat& color(int level) const { return color_[level - 1]; }

 private:
  int plane_count_, pad_;
  BorderRule border_;
  cv::Size size_;
  cv::Mat index_, plane_map_;
  std::vector<cv::Mat> channels_;
  std::vector<std::vector<cv::Mat>> planes_;
  std::vector<cv::Mat> color_;
};

// The footprint gather over `window` (empty = whole image) of the scene the
// pyramid was built from (`color` CV_32FC3 and `stack` are its unpadded
// inputs); the pyramid needs rays.max_level() levels and a pad of
// FootprintPad(rays).
// The border pad a pyramid needs for these rays: their reach, plus a packet.
int FootprintPad(const FootprintRays& rays);
// The (level, plane) pairs the rays' groups read, for rays.max_level() levels.
PyramidPlanes PyramidPlanesFor(const FootprintRays& rays);

// kAuto picks AVX-512 when the CPU has it (checked at run time), else the
// portable kernel. Both are one source (vector extensions) with packets of 16
// pixels: the portable kernel in two slices of 8 lanes, AVX-512 in one of 16;
// kPortable16 is the 16-lane slice compiled for the build's target, so that a
// CPU without AVX-512 can check that the slicing changes nothing. All give
// bit-identical images.
enum class FootprintKernel { kAuto, kPortable, kAvx512, kPortable16 };
bool FootprintKernelAvailable(FootprintKernel kernel);
cv::Mat GatherFootprints(const FootprintRays& rays, const cv::Mat& color, const PlaneStack& stack,
                         const PlanePyramid& pyramid, cv::Rect window = {},
                         FootprintKernel kernel = FootprintKernel::kAuto);

}  // namespace lgtsim
