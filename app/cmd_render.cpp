// lgtsim render: the simulated view of a scene through an eye (the tree).
#include <cstdio>
#include <memory>

#include "app/cli_options.h"
#include "app/commands.h"
#include "app/lca_render.h"
#include "app/messages.h"
#include "app/provenance.h"
#include "app/render_job.h"
#include "core/chromatic_eye.h"
#include "core/error.h"
#include "core/image.h"
#include "core/planes.h"
#include "lgt/diffraction.h"
#include "lgt/render.h"

namespace lgtsim::cli {

namespace {

void PrintStats(const RenderResult& r, const RenderSettings& settings, int filled_pixels) {
  std::printf("gather %s\nrays %d\nplanes %zu\n", Name(settings.model), r.ray_count, r.plane_diopters.size());
  if (settings.model == GatherModel::kTree) {
    std::printf("nodes %d\nnodes_per_level", r.tree.node_count());
    for (int n : r.tree.NodesPerLevel()) std::printf(" %d", n);
    std::printf("\n");
  } else {
    std::printf("lattice_radius %d\npyramid_levels %d\n", r.footprints.radius_steps,
                r.footprints.max_level());
  }
  std::printf("plane_diopters");
  for (double d : r.plane_diopters) std::printf(" %.4f", d);
  std::printf("\nborder_band_px %d\nfilled_depth_pixels %d\nbuild_ms %.4f\ngather_ms %.3f\n",
              r.border_band_px, filled_pixels, r.build_ms, r.gather_ms);
}

struct RenderCommand {
  RenderJob job;
  bool stats = false;
  int threads = 0;

  void Run(const CLI::App& sub) const {
    CheckRenderOutputs(job);
    const ThreadLimit limit(threads);
    SceneCache cache;
    const RenderOutcome o = RunRender(job, cache);
    WriteRenderOutputs(job, o, CommandJson(sub, "render", {"--output", "--save-planes", "--from-sidecar"}));
    const RenderResult& r = o.result;
    Info(
        "lgtsim: %dx%d, %zu planes (%.3f to %.3f D), %s gather, %d rays: build %.3f ms, gather %.1f ms -> "
        "%s\n",
        o.image.cols, o.image.rows, r.plane_diopters.size(), r.plane_diopters.front(),
        r.plane_diopters.back(), Name(o.settings.model), r.ray_count, r.build_ms, r.gather_ms,
        job.output.c_str());
    if (stats) {
      PrintStats(r, o.settings, o.filled_pixels);
      std::printf("%s", EyeNotesStats(o.eye, o.notes).c_str());
      if (job.lca) {
        const auto d = ChannelChromaticDefocus();
        std::printf("lca_defocus_D %.6f %.6f %.6f\n", d[0], d[1], d[2]);
      }
    }
  }
};

}  // namespace

void AddRenderCommand(CLI::App& app) {
  auto cmd = std::make_shared<RenderCommand>();
  CLI::App* sub = app.add_subcommand("render",
                                     "Simulate the view through an eye (the footprint gather, or the paper's "
                                     "light-gathering tree). Writes PNG (8-bit sRGB), JPEG, or "
                                     "EXR/TIFF/PFM (linear float) or .npy by extension, and OUT.json beside "
                                     "it (the sidecar: parameters, eye, "
                                     "version, timings, input hashes).");
  AddRenderJobOptions(sub, cmd->job);
  sub->add_flag("--stats", cmd->stats,
                "print rays, nodes per level (tree), the border band, build and gather time on stdout");
  AddThreadsOption(sub, cmd->threads);
  sub->callback([cmd, sub] { cmd->Run(*sub); });
}

}  // namespace lgtsim::cli
