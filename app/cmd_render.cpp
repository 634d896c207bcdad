// lgtsim render: the simulated view of a scene through an eye (the tree).
#include <cstdio>
#include <memory>

#include "app/cli_options.h"
#include "app/commands.h"
#include "core/error.h"
#include "core/image.h"
#include "core/planes.h"
#include "lgt/render.h"

namespace lgtsim::cli {

namespace {

struct RenderCommand {
  SceneArgs scene;
  EyeArgs eye;
  RenderArgs model;
  std::string output, save_planes;
  bool stats = false;
  int threads = 0;

  void Run() const {
    RequireWritableImagePath(output);
    if (!save_planes.empty()) RequireWritableImagePath(save_planes);
    const ThreadLimit limit(threads);
    const RgbdScene s = LoadScene(scene);
    EyeNotes notes;
    const Eye e = MakeEye(eye, &notes);
    const RenderSettings settings = MakeRenderSettings(model, s, &e);
    const RenderResult r = Render(s, e, settings);
    if (!save_planes.empty()) {
      const cv::Mat colored = ColorizePlaneIndex(r.plane_index, static_cast<int>(r.plane_diopters.size()));
      WriteImage(save_planes, settings.window.empty() ? colored : colored(settings.window).clone());
    }
    WriteImage(output, r.image);
    std::fprintf(stderr, "lgtsim: %dx%d, %zu planes (%.3f to %.3f D), %d rays, %d nodes: build %.3f ms, gather %.1f ms -> %s\n",
                 r.image.cols, r.image.rows, r.plane_diopters.size(), r.plane_diopters.front(),
                 r.plane_diopters.back(), r.tree.ray_count, r.tree.node_count(), r.build_ms, r.gather_ms,
                 output.c_str());
    if (stats) {
      std::printf("rays %d\nplanes %zu\nnodes %d\nnodes_per_level", r.tree.ray_count, r.plane_diopters.size(),
                  r.tree.node_count());
      for (int n : r.tree.NodesPerLevel()) std::printf(" %d", n);
      std::printf("\nplane_diopters");
      for (double d : r.plane_diopters) std::printf(" %.4f", d);
      std::printf("\nfilled_depth_pixels %d\nbuild_ms %.4f\ngather_ms %.3f\n", s.filled_pixels, r.build_ms,
                  r.gather_ms);
      std::printf("%s", EyeNotesStats(e, notes).c_str());
    }
  }
};

}  // namespace

void AddRenderCommand(CLI::App& app) {
  auto cmd = std::make_shared<RenderCommand>();
  CLI::App* sub = app.add_subcommand(
      "render",
      "Simulate the view through an eye with a light-gathering tree. Writes PNG (8-bit sRGB), JPEG, or "
      "EXR/TIFF/PFM (linear float) by extension.");
  AddSceneOptions(sub, cmd->scene);
  AddEyeOptions(sub, cmd->eye);
  AddRenderOptions(sub, cmd->model);
  sub->add_option("-o,--output", cmd->output, "output image (.png, .jpg, .exr, .tif, .pfm)")->required();
  sub->add_option("--save-planes", cmd->save_planes, "also write the plane-index map in Table 1's colours");
  sub->add_flag("--stats", cmd->stats, "print nodes per level, build and gather time on stdout");
  AddThreadsOption(sub, cmd->threads);
  sub->callback([cmd] { cmd->Run(); });
}

}  // namespace lgtsim::cli
