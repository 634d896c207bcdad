// One simulated view: the scene's depth planes, the tree for the eye, and the
// gather, with the timings and counts `lgtsim render --stats` prints. This is
// the entry point the CLI, the benchmarks and the reports share, so they all
// render the same way. Colours are mixed in linear light unless
// `mix_encoded` (the paper's literal, sRGB-encoded mixing): then the gather
// runs on encoded values and the result is decoded back to linear.
#pragma once
#include <opencv2/core.hpp>
#include <vector>

#include "core/eye.h"
#include "core/planes.h"
#include "core/pupil.h"
#include "core/scene.h"
#include "lgt/light_gathering_tree.h"

namespace lgtsim {

struct RenderSettings {
  int planes = 14;         // NP
  int rays = 314;          // requested NR; the closest pupil grid is used (314 -> 317)
  bool mix_encoded = false;
  cv::Rect window;         // empty = whole image
};

struct RenderResult {
  cv::Mat image;           // CV_32FC3 linear, the window's size
  cv::Mat plane_index;     // CV_8UC1, full image
  LightGatheringTree tree;
  std::vector<double> plane_diopters;
  double build_ms = 0, gather_ms = 0;
};

RenderResult Render(const RgbdScene& scene, const Eye& eye, const RenderSettings& settings);

// Parses "X,Y,W,H" (pixels) and checks it against the image size.
cv::Rect ParseCrop(const std::string& text, cv::Size image);

}  // namespace lgtsim
