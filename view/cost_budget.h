// The cost of a render estimated before any work, and the budget it must fit
// (`--max-seconds`, `--max-memory`): render, animate, batch jobs and viewer
// frames go through MakeRenderSettings, which checks the gather; psf and
// --diffraction check the Airy kernel; trace keeps its own ray count check
// (RequireFeasible). The estimate counts the work the render will do (the
// footprint gather's cells, plane groups and taps, its pyramid's levels;
// the tree's ray-plane steps and the runs each pixel visits) at rates of one
// thread's CPU time, divided by the threads the render may use. The rates
// and how close the estimate comes to measured renders:
// bench/cost_model_check, reports/cost_model.md.
#pragma once
#include <opencv2/core.hpp>

#include <string>
#include <vector>

#include "core/eye.h"
#include "core/scene.h"
#include "lgt/footprint_gather.h"
#include "lgt/render.h"

namespace lgtsim {

struct Budget {
  double max_seconds = 300;  // --max-seconds
  double max_gb = 8;         // --max-memory (GB of 10^9 bytes)
};

struct CostEstimate {
  double seconds = 0, bytes = 0;
  std::string what;  // what was counted, for the message
};

// What the footprint gather's cost is counted in (per output pixel, taps
// summed over the rays' plane groups): groups that hold every plane (summed
// into one kernel), other groups on level 0 (the colour and plane map) and
// on the box levels (four pyramid loads a tap); the pyramid's planes times
// levels built, its colour levels and its padded pixels.
struct FootprintWork {
  double whole_taps = 0, base_taps = 0, level_taps = 0;
  double plane_levels = 0, colour_levels = 0, padded_pixels = 0;
  int cells = 0, groups = 0;
};
FootprintWork CountFootprintWork(const FootprintRays& rays, cv::Size image);
// The tree's runs each pixel visits (lgt/packed_tree.h), weighted by the
// share of pixels at or beyond a run's first plane (a nearer plane stops the
// ray), and its runs: counted on the packed tree when it is cheap to build
// (`counted`), else extrapolated from two smaller trees.
struct TreeWork {
  double visits = 0, runs = 0;
  bool counted = false;
};
TreeWork CountTreeWork(const RenderSettings& settings, const PlaneStack& stack, const RgbdScene& scene,
                       const Eye& eye);

// The render of `scene` (its window when settings.window is set) with
// `settings` for `eye`; `renders` renders of it (3 with --lca), on `threads`
// threads (0: as many as TBB may use, at most the cores). Builds the
// footprint rays or the tree to count them where that is cheap (at most 2e5
// footprints or 4e6 ray-plane steps, about half a second).
CostEstimate EstimateRender(const RenderSettings& settings, const RgbdScene& scene, const Eye& eye,
                            int renders = 1, int threads = 0);
// The Airy kernels of --diffraction (3 channels): (2R + 1)^2 pixels of sub^2
// samples each (lgt/diffraction.h), ~5e6 samples a second; throws, as
// AiryPattern would after the render, beyond R = 1024 px.
CostEstimate EstimateAiry(double pupil_mm, double focal_px);
// Throws Error (a usage error) when the estimate exceeds the budget, naming
// the estimate, what was counted and the options to lower or raise.
void RequireWithinBudget(const std::string& command, const CostEstimate& e, const Budget& b,
                         const std::string& advice);

}  // namespace lgtsim
