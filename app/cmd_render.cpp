// lgtsim render: the simulated view of a scene through an eye (the tree).
#include <cstdio>
#include <memory>

#include "app/cli_options.h"
#include "app/messages.h"
#include "app/commands.h"
#include "app/lca_render.h"
#include "core/chromatic_eye.h"
#include "core/error.h"
#include "core/image.h"
#include "core/planes.h"
#include "lgt/render.h"

namespace lgtsim::cli {

namespace {

// The part of the rendered window whose pixels do not depend on the border
// rule: at least border_band_px from every image edge.
cv::Mat InteriorOf(const RenderResult& r, cv::Rect window, cv::Size image) {
  if (window.empty()) window = {0, 0, image.width, image.height};
  const int b = r.border_band_px;
  const cv::Rect inner = cv::Rect(b, b, image.width - 2 * b, image.height - 2 * b) & window;
  Require(inner.area() > 0, "--border crop: every pixel depends on the border rule (the blur reaches " +
                                std::to_string(b) + " px)");
  return r.image(inner - window.tl()).clone();
}

void PrintStats(const RenderResult& r, const RenderSettings& settings, const RgbdScene& s) {
  std::printf("gather %s\nrays %d\nplanes %zu\n", Name(settings.model), r.ray_count, r.plane_diopters.size());
  if (settings.model == GatherModel::kTree) {
    std::printf("nodes %d\nnodes_per_level", r.tree.node_count());
    for (int n : r.tree.NodesPerLevel()) std::printf(" %d", n);
    std::printf("\n");
  } else {
    std::printf("lattice_radius %d\npyramid_levels %d\n", r.footprints.radius_steps, r.footprints.max_level());
  }
  std::printf("plane_diopters");
  for (double d : r.plane_diopters) std::printf(" %.4f", d);
  std::printf("\nborder_band_px %d\nfilled_depth_pixels %d\nbuild_ms %.4f\ngather_ms %.3f\n", r.border_band_px,
              s.filled_pixels, r.build_ms, r.gather_ms);
}

struct RenderCommand {
  SceneArgs scene;
  EyeArgs eye;
  RenderArgs model;
  std::string output, save_planes;
  bool stats = false, lca = false;
  int threads = 0;

  void Run() const {
    RequireWritableImagePath(output);
    if (!save_planes.empty()) RequireWritableImagePath(save_planes);
    RequireDistinctFiles({{"--output", output}, {"--save-planes", save_planes}},
                         {{"--color", scene.color_path}, {"--depth", scene.depth_path}});
    const ThreadLimit limit(threads);
    EyeNotes notes;
    const Eye e = MakeEye(eye, &notes);
    const RgbdScene s = SceneForEye(LoadScene(scene), notes);
    const RenderSettings settings = MakeRenderSettings(model, s, &e);
    if (lca) Info("%s", LcaMessage().c_str());
    const RenderResult r = lca ? RenderWithLca(s, e, settings) : Render(s, e, settings);
    if (!save_planes.empty()) {
      const cv::Mat colored = ColorizePlaneIndex(r.plane_index, static_cast<int>(r.plane_diopters.size()));
      WriteImage(save_planes, settings.window.empty() ? colored : colored(settings.window).clone());
    }
    const cv::Mat image = model.border == "crop" ? InteriorOf(r, settings.window, s.color.size()) : r.image;
    WriteImage(output, image);
    Info("lgtsim: %dx%d, %zu planes (%.3f to %.3f D), %s gather, %d rays: build %.3f ms, gather %.1f ms -> %s\n",
                 image.cols, image.rows, r.plane_diopters.size(), r.plane_diopters.front(), r.plane_diopters.back(),
                 Name(settings.model), r.ray_count, r.build_ms, r.gather_ms, output.c_str());
    if (stats) {
      PrintStats(r, settings, s);
      std::printf("%s", EyeNotesStats(e, notes).c_str());
      if (lca) {
        const auto d = ChannelChromaticDefocus();
        std::printf("lca_defocus_D %.6f %.6f %.6f\n", d[0], d[1], d[2]);
      }
    }
  }
};

}  // namespace

void AddRenderCommand(CLI::App& app) {
  auto cmd = std::make_shared<RenderCommand>();
  CLI::App* sub = app.add_subcommand(
      "render",
      "Simulate the view through an eye (the footprint gather, or the paper's light-gathering tree). Writes PNG (8-bit sRGB), JPEG, or "
      "EXR/TIFF/PFM (linear float) by extension.");
  AddSceneOptions(sub, cmd->scene);
  AddEyeOptions(sub, cmd->eye);
  AddRenderOptions(sub, cmd->model);
  AddGatherOptions(sub, cmd->model);
  AddLcaOption(sub, cmd->lca);
  sub->add_option("-o,--output", cmd->output, "output image (.png, .jpg, .exr, .tif, .pfm)")->required();
  sub->add_option("--save-planes", cmd->save_planes, "also write the plane-index map in Table 1's colours");
  sub->add_flag("--stats", cmd->stats,
                "print rays, nodes per level (tree), the border band, build and gather time on stdout");
  AddThreadsOption(sub, cmd->threads);
  sub->callback([cmd] { cmd->Run(); });
}

}  // namespace lgtsim::cli
