// lgtsim psf: the image of a single point at a given distance.
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <memory>
#include <optional>

#include "app/cli_options.h"
#include "app/commands.h"
#include "app/lca_render.h"
#include "app/messages.h"
#include "app/provenance.h"
#include "core/chromatic_eye.h"
#include "core/error.h"
#include "core/image.h"
#include "core/timer.h"
#include "core/worn_lens.h"
#include "lgt/diffraction.h"
#include "lgt/footprint_gather.h"
#include "lgt/point_spread.h"
#include "view/cost_budget.h"

namespace lgtsim::cli {

namespace {

struct PsfCommand {
  EyeArgs eye;
  std::optional<double> diopters, distance_m;
  double focal_px = 1000;
  int rays = 314, size = 0, lattice = 0;
  std::string output, normalize = "peak", gather = "footprint", from_sidecar;
  bool lca = false, diffraction = false, no_sidecar = false;

  void Run(const CLI::App& sub) const {
    const auto start = std::chrono::steady_clock::now();
    Require(from_sidecar.empty(),
            "--from-sidecar follows the command's name: lgtsim psf --from-sidecar FILE -o OUT");
    RequireWritableImagePath(output);
    RequireDistinctFiles(
        {{"--output", output}, {"the sidecar of --output", no_sidecar ? "" : SidecarPath(output)}},
        {{"--zernike", eye.zernike}});
    Require(diopters.has_value() != distance_m.has_value(), "give exactly one of --diopters and --distance");
    if (distance_m) Require(std::isfinite(*distance_m) && *distance_m > 0, "--distance must be > 0 m");
    const double object_D = diopters ? *diopters : 1.0 / *distance_m;
    Require(std::isfinite(object_D) && object_D > 0, "--diopters must be > 0");
    Require(std::isfinite(focal_px) && focal_px > 0, "--focal-px must be > 0");
    EyeNotes notes;
    const Eye e = MakeEye(eye, &notes);
    // Through a worn lens the point is seen at RenderDiopters (core/worn_lens.h).
    const double D = notes.worn_lens ? RenderDiopters(object_D, *notes.worn_lens) : object_D;
    Require(lattice >= 0 && lattice <= 64, "--lattice must be 0 (auto) to 64 cells");
    const bool tree = gather == "tree";
    // Before any work: the image's size from the largest ray offset, and the Airy kernels.
    // --diffraction renders on a finer grid (AiryOversampling); one channel: the refraction's
    // 555 nm; with --lca each primary's own.
    const double ref_nm = kLcaReferenceWavelengthUm * 1e3;
    const std::array<double, 3> nm = lca ? ChannelWavelengthsNm() : std::array{ref_nm, ref_nm, ref_nm};
    const double blur_side = 2 * MaxRayOffsetPx(e, D, focal_px) + 3;  // an absurd eye's is 1e20 px or more
    double blur_px = blur_side - 3;
    for (int c = 0; c < 3 && lca; ++c)
      blur_px = std::max(blur_px, 2 * MaxRayOffsetPx(ChannelEye(e, c), D, focal_px));
    const int fine = diffraction && blur_side < 1e9
                         ? AiryOversampling(e.pupil_mm, std::min({nm[0], nm[1], nm[2]}), focal_px, blur_px,
                                            static_cast<int>(blur_side))
                         : 1;
    const double side = blur_side * fine;
    CostEstimate cost;
    cost.bytes = side * side * 3 * 4 * 4;  // three channels and the working copies (and DFT) beside them
    cost.seconds = side * side * (lca ? 3 : 1) *
                   (tree ? rays : double(PupilCells(lattice ? lattice : 4).size())) / 1e9 * (tree ? 1 : 14);
    char what[96];
    std::snprintf(what, sizeof what, "a point spread image of %.0f x %.0f pixels", side, side);
    cost.what = what;
    if (diffraction) {
      const CostEstimate airy = EstimateAiry(e.pupil_mm, focal_px * fine);
      cost.seconds += airy.seconds;
      cost.what += " and " + airy.what;
    }
    RequireWithinBudget("psf", cost, {}, "lower --focal-px, the defocus or the pupil");
    const PupilGrid grid = tree ? MakePupilGrid(rays) : PupilGrid{};
    // The point's geometric image at focal length f, side n (0: fits the blur).
    auto geometric = [&](double f, int n) {
      if (tree) return lca ? PointSpreadWithLca(e, grid, D, f, n) : RenderPointSpread(e, grid, D, f, n);
      if (!lca) return RenderFootprintPointSpread(e, lattice, D, f, n);
      int side = n;  // one footprint PSF per channel eye, on one common size
      for (int c = 0; c < 3 && n == 0; ++c)
        side = std::max(side, RenderFootprintPointSpread(ChannelEye(e, c), lattice, D, f).rows);
      std::vector<cv::Mat> channels(3);
      for (int c = 0; c < 3; ++c)
        channels[c] = RenderFootprintPointSpread(ChannelEye(e, c), lattice, D, f, side);
      cv::Mat merged;
      cv::merge(channels, merged);
      return merged;
    };
    cv::Mat psf;
    if (diffraction) {
      psf = PointSpreadWithDiffraction(geometric, blur_px, e.pupil_mm, focal_px, nm, size);
      Info("lgtsim: --diffraction: Airy first zero %.3f px at %g nm\n",
           AiryFirstZeroPx(e.pupil_mm, nm[1], focal_px), nm[1]);
    } else {
      psf = geometric(focal_px, size);
    }
    double peak;
    cv::minMaxLoc(psf.reshape(1), nullptr, &peak);  // one peak over all channels keeps the colours
    const double expected_axis = focal_px * e.pupil_mm * 1e-3 * std::abs(D - e.PowerAlongAxis());
    const double expected_across = focal_px * e.pupil_mm * 1e-3 * std::abs(D - e.PowerAcrossAxis());
    // Measured on the rendered image, so higher orders, diffraction and --lca count.
    const MomentEllipse moments = MeasureMomentEllipse(psf);
    if (normalize == "peak" && peak > 0) psf /= peak;
    nlohmann::json fields = CommandJson(sub, "psf", {"--output", "--from-sidecar"});
    fields["eye"] = EyeJson(e, notes);
    fields["point"] = {{"diopters_seen", D},
                       {"blur_diameter_px", {expected_axis, expected_across}},
                       {"moment_diameter_px", {moments.major_px, moments.minor_px}},
                       {"moment_major_axis_deg", moments.major_angle_deg},
                       {"size_px", psf.cols}};
    fields["inputs"] = InputsJson({{"--zernike", eye.zernike}});
    fields["timings_ms"] = {{"total", MsSince(start)}};
    WriteImageWithSidecar(output, psf, /*encode_srgb=*/false, Sidecar(fields), !no_sidecar);
    Info(
        "lgtsim: point at %.4f D, %s gather: blur diameter %.2f px along the axis, %.2f px across, %dx%d -> "
        "%s\n",
        D, tree ? ("tree, " + std::to_string(grid.count()) + " rays").c_str() : "footprint", expected_axis,
        expected_across, psf.cols, psf.rows, output.c_str());
    Info(
        "lgtsim: measured second-moment diameters (the uniform ellipse's; all aberrations included): "
        "%.2f px at %.1f deg, %.2f px across\n",
        moments.major_px, moments.major_angle_deg, moments.minor_px);
    if (lca) {
      Info("%s", LcaMessage().c_str());
      const char* names[] = {"R", "G", "B"};
      for (int c = 0; c < 3; ++c) {
        const Eye ec = ChannelEye(e, c);
        Info("lgtsim: --lca %s: blur diameter %.2f px along the axis, %.2f px across\n", names[c],
             focal_px * ec.pupil_mm * 1e-3 * std::abs(D - ec.PowerAlongAxis()),
             focal_px * ec.pupil_mm * 1e-3 * std::abs(D - ec.PowerAcrossAxis()));
      }
    }
  }
};

}  // namespace

void AddPsfCommand(CLI::App& app) {
  auto cmd = std::make_shared<PsfCommand>();
  CLI::App* sub = app.add_subcommand(
      "psf",
      "Render the image of a single point (the point spread function of the footprint gather or the tree).");
  AddEyeOptions(sub, cmd->eye);
  sub->add_option("--diopters", cmd->diopters, "the point's dioptric distance (1/m)")
      ->check(InRange(1e-3, 100, "D"));
  sub->add_option("--distance", cmd->distance_m, "the point's distance in metres (instead of --diopters)")
      ->check(InRange(0.01, 1e9, "m"));
  sub->add_option("--focal-px", cmd->focal_px, "focal length in pixels")
      ->check(InRange(kMinFocalPx, kMaxFocalPx, "px"))
      ->capture_default_str();
  sub->add_option("--gather", cmd->gather, "footprint (the default) or tree (the paper's, with --rays)")
      ->check(CLI::IsMember({"footprint", "tree"}))
      ->capture_default_str();
  sub->add_option("--lattice", cmd->lattice, "footprint: pupil lattice radius in cells, 0 = auto")
      ->check(WholeInRange(0, 64))
      ->capture_default_str();
  sub->add_option("--rays", cmd->rays, "tree: pupil-grid rays requested (314 -> 317)")
      ->check(WholeInRange(1, kMaxPupilRays))
      ->capture_default_str();
  sub->add_option("--size", cmd->size, "image side in pixels, odd [default: fits the blur]")
      ->check(WholeInRange(0, 8191));
  sub->add_option("--normalize", cmd->normalize, "peak: brightest pixel 1 (for viewing); sum: energy 1")
      ->check(CLI::IsMember({"peak", "sum"}))
      ->capture_default_str();
  AddLcaOption(sub, cmd->lca);
  AddDiffractionOption(sub, cmd->diffraction);
  sub->add_option("-o,--output", cmd->output, "output image (.png, .exr, .tif, .pfm, .npy)")->required();
  AddSidecarOptions(sub, cmd->from_sidecar, cmd->no_sidecar);
  sub->callback([cmd, sub] { cmd->Run(*sub); });
}

}  // namespace lgtsim::cli
