// The cost of a render estimated before any work, and the budget it must fit
// (`--max-seconds`, `--max-memory`): render, animate, batch jobs and viewer
// frames go through MakeRenderSettings, which checks the gather; psf and
// --diffraction check the Airy kernel; trace keeps its own ray count check
// (RequireFeasible). The rates are measured on the 2-core development
// machine (741x500 Motorcycle, quiet): the tree builds ~3e6 ray-plane nodes
// a second (65,101 rays x 255 planes: 4.4 s) and gathers ~2e9 node visits a
// second, a pixel visiting at most min(rays, 1 + blur^2) nodes a plane (317
// rays, 14 planes, S = 30 D: 0.87 s measured, 0.82 s estimated); the
// footprint gather visits cells x planes a pixel at ~1e9 a second (lattice
// 16, S = 3 D: 4.5 s measured and estimated; plane groups make large blurs
// cheaper, so this bounds them from above). Memory: the plane stack and its
// box pyramid (planes x pixels x 16 bytes x 4/3), the tree's nodes
// (~32 bytes each).
#pragma once
#include <opencv2/core.hpp>

#include <string>

#include "core/eye.h"
#include "core/scene.h"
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

// The render of `scene` (its window when settings.window is set) with
// `settings` for `eye`; `renders` renders of it (3 with --lca).
CostEstimate EstimateRender(const RenderSettings& settings, const RgbdScene& scene, const Eye& eye,
                            int renders = 1);
// The Airy kernels of --diffraction (3 channels): (2R + 1)^2 pixels of sub^2
// samples each (lgt/diffraction.h), ~5e6 samples a second; throws, as
// AiryPattern would after the render, beyond R = 1024 px.
CostEstimate EstimateAiry(double pupil_mm, double focal_px);
// Throws Error (a usage error) when the estimate exceeds the budget, naming
// the estimate, what was counted and the options to lower or raise.
void RequireWithinBudget(const std::string& command, const CostEstimate& e, const Budget& b,
                         const std::string& advice);

}  // namespace lgtsim
