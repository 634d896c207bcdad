// `lgtsim bench --blur-sweep`: each method's time and accuracy over the
// largest blur diameter of the frame (about 1, 3, 10, 30 and 100 px), at each
// size. The eye is a relaxed myope whose far plane blurs by the target; each
// method is scored against a converged stratified trace of the same plane
// stack on a window across the scene's depth edges, overall and in the band
// around depth edges: the footprint gather against the trace with linear
// reconstruction (its model), the others against the nearest-cell trace (the
// tree's). Methods: the footprint gather (the default), the
// paper's 317-ray tree, the tree with --rays auto, layered convolution, and
// the ray tracer at equal time and at equal quality (the samples per pixel it
// needs to reach the default's SSIM on the window).
#pragma once
#include <nlohmann/json.hpp>
#include <vector>

#include "core/scene.h"

namespace lgtsim::cli {

struct BlurSweepOptions {
  std::vector<int> sizes{1, 2};
  std::vector<double> blurs_px{1, 3, 10, 30, 100};
  double pupil_mm = 4;
  int planes = 14;
  int reference_spp = 4096;
  int max_equal_quality_spp = 4096;
  int window = 128;      // side of the scored window (pixels, at every size)
  int edge_band_px = 3;  // depth-edge band: within this distance of a jump of >= 2 planes
  int runs = 3;          // timed runs (median)
  uint64_t seed = 1;
};

nlohmann::json BlurSweep(const RgbdScene& scene, const BlurSweepOptions& options);
// A table of the sweep on stdout.
void PrintBlurSweep(const nlohmann::json& sweep);

}  // namespace lgtsim::cli
