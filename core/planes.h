// Depth planes (optics-model.md, "Depth planes"): NP planes evenly spaced in
// diopters from the nearest scene diopter D_near (plane 0) to the farthest
// D_far (plane NP - 1); each pixel belongs to the nearest plane in diopters.
// NP = 1, or a scene of one depth, is a single plane (at the midpoint of the
// dioptric range when NP = 1 but the scene spans several depths).
// The plane index map is one byte per pixel, so at most 255 planes.
//
// A PlaneStack is the discretised scene every renderer reads: the planes and
// the plane of each pixel, built once by MakePlaneStack and passed as one
// value to the tree's gather, the ray tracer, the footprint pyramid and the
// layered convolution, so "tree == tracer" holds because they read the same
// stack, not because each rebuilt it the same way.
#pragma once
#include <opencv2/core.hpp>
#include <vector>

#include "core/scene.h"

namespace lgtsim {

class DepthPlanes {
 public:
  // Planes spanning [d_far, d_near] diopters.
  DepthPlanes(double d_near, double d_far, int count);
  // Planes spanning the scene's dioptric range.
  static DepthPlanes ForDepth(const cv::Mat& depth_m, int count);

  int count() const { return static_cast<int>(diopters_.size()); }
  double diopters(int k) const { return diopters_[k]; }
  const std::vector<double>& all_diopters() const { return diopters_; }
  // Index of the nearest plane to dioptric distance D.
  int Nearest(double diopters) const;
  // CV_8UC1 plane index per pixel.
  cv::Mat IndexMap(const cv::Mat& depth_m) const;

 private:
  std::vector<double> diopters_;  // plane 0 nearest (largest D)
};

struct PlaneStack {
  DepthPlanes planes;
  // CV_8UC1, continuous: the plane of each pixel, < planes.count(). Copies
  // of a stack share these pixels: readers never write into them.
  cv::Mat index;
  int count() const { return planes.count(); }
  cv::Size size() const { return index.size(); }
};
// DepthPlanes::ForDepth and IndexMap of a depth map (CV_32FC1, metres, finite
// and > 0), or of a scene's.
PlaneStack MakePlaneStack(const cv::Mat& depth_m, int plane_count);
PlaneStack MakePlaneStack(const RgbdScene& scene, int plane_count);
// What a rendering method and the ray tracer must agree on for their images
// to be compared pixel for pixel: the plane count NP, the pupil grid's ray
// count NR (the tree, `trace --sampling grid`), the colour mixing and the
// output window. RenderSettings and TraceSettings extend it, and copying
// this base copies all of it (app's CopyPlaneModel).
struct PlaneModelSettings {
  int planes = 14;           // NP
  int rays = 314;            // requested NR; the closest pupil grid is used (314 -> 317)
  bool mix_encoded = false;  // mix sRGB-encoded values (the paper, literally); default linear
  cv::Rect window;           // output window in full-image pixels; empty = whole image
};

// Where a beam reads one plane, relative to where its ray crosses it: the
// crossing's offset o from its pixel (pixels, columns right, rows down) is
// read at centre + scale (o - centre), per axis. The footprint gather's
// spread match sets it on each level-0 plane (FootprintRays::crossing_scale,
// lgt/footprint_rays.cpp; docs/model-choices.md, "The interpolation's
// spread"), and the ray tracer's linear reconstruction takes it as given
// (TraceSettings::crossing_scale), so both read the same model. The default
// is the identity.
struct CrossingScale {
  double centre_x = 0, centre_y = 0, scale_x = 1, scale_y = 1;
  double X(double ox) const { return centre_x + scale_x * (ox - centre_x); }
  double Y(double oy) const { return centre_y + scale_y * (oy - centre_y); }
};

// Throws unless `stack` is a CV_8UC1 map of `size` (`what`: who reads it).
void RequireStackOfSize(const PlaneStack& stack, cv::Size size, const std::string& what);

// The plane-index map coloured like the paper's Table 1 (CV_32FC3, linear
// RGB): a fixed 14-colour palette from plane 0 (nearest) to 13, interpolated
// when there are more planes.
cv::Mat ColorizePlaneIndex(const cv::Mat& index_map, int plane_count);

}  // namespace lgtsim
