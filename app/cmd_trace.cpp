// lgtsim trace: the simulated view by distributed ray tracing over the same
// plane-discretized scene (raytrace/plane_stack_tracer.h): `grid` sampling
// shoots the tree's own rays (and must equal `render --gather tree`),
// `stratified` gives converged references (`--reconstruction linear
// --plane-merge 0.5 --match-spread`: of the default render's model).
#include <chrono>
#include <cstdio>
#include <memory>

#include "app/cli_options.h"
#include "app/commands.h"
#include "app/messages.h"
#include "app/provenance.h"
#include "core/error.h"
#include "core/image.h"
#include "core/timer.h"
#include "raytrace/plane_stack_tracer.h"

namespace lgtsim::cli {

namespace {

struct TraceCommand {
  SceneArgs scene;
  EyeArgs eye;
  RenderArgs model;
  TraceModelArgs trace_model;
  std::string output, sampling = "stratified", method = "packet16";
  int spp = 256;
  bool spp_given = false;
  uint64_t seed = 1;
  bool stats = false, no_sidecar = false;
  int threads = 0;
  std::string from_sidecar;

  std::vector<std::pair<std::string, std::string>> Inputs() const {
    return {{"--scene", scene.scene_dir},
            {"--color", scene.color_path},
            {"--depth", scene.depth_path},
            {"--calib", scene.calib_path},
            {"--zernike", eye.zernike}};
  }

  void Run(const CLI::App& sub) const {
    // Check everything cheap before the long work, so bad input fails at once.
    Require(from_sidecar.empty(),
            "--from-sidecar follows the command's name: lgtsim trace --from-sidecar FILE -o OUT");
    Require(spp >= 1, "--spp must be >= 1 (samples per pixel), got " + std::to_string(spp));
    RequireWritableImagePath(output);
    RequireDistinctFiles(
        {{"--output", output}, {"the sidecar of --output", no_sidecar ? "" : SidecarPath(output)}}, Inputs());
    TraceSettings settings;
    settings.sampling = ParsePupilSampling(sampling);
    settings.method = ParseTraceMethod(method);
    settings.reconstruction = ParseTraceModel(trace_model);
    Require(!(spp_given && settings.sampling == PupilSampling::kGrid),
            "--spp applies to --sampling stratified; --sampling grid shoots the tree's --rays");
    const ThreadLimit limit(threads);
    EyeNotes notes;
    const Eye e = MakeEye(eye, &notes);
    const auto load_start = std::chrono::steady_clock::now();
    const RgbdScene s = SceneForEye(LoadScene(scene), notes);
    const double load_ms = MsSince(load_start);
    const RenderSettings render = MakeRenderSettings(model, s, &e);  // --planes/--rays auto need the eye
    CopyPlaneModel(render, settings);
    settings.spp = spp;
    settings.seed = seed;
    const cv::Size size = render.window.empty() ? s.color.size() : render.window.size();
    const bool grid = settings.sampling == PupilSampling::kGrid;
    const int per_pixel = grid ? settings.rays : spp;
    RequireFeasible("tracing " + std::to_string(size.width) + "x" + std::to_string(size.height) +
                        " pixels at " + std::to_string(per_pixel) + " rays per pixel",
                    double(size.area()) * per_pixel, kTraceRaysPerSecond, kMaxRunSeconds,
                    grid ? "lower --rays, or trace a --crop" : "lower --spp, or trace a --crop");
    // Progress on stderr, at most every 2 s, once a run has taken that long.
    const auto start = std::chrono::steady_clock::now();
    auto last = start;
    settings.progress = [&](int done, int total) {
      const auto now = std::chrono::steady_clock::now();
      if (done < total && now - last < std::chrono::seconds(2)) return;
      if (now - start < std::chrono::seconds(2)) return;
      last = now;
      Info("lgtsim: trace: %d/%d rows (%.0f %%)\n", done, total, 100.0 * done / total);
    };

    PlaneStackTracer tracer(s, settings.planes);
    SetTraceModel(trace_model, e, tracer.planes(), s.focal_px,
                  settings);  // the footprint gather's groups, spread
    TraceStats st;
    const cv::Mat image = tracer.Trace(e, settings, &st);
    nlohmann::json fields = CommandJson(sub, "trace", {"--output", "--from-sidecar"});
    fields["eye"] = EyeJson(e, notes);
    fields["scene"] = {{"width", s.width()},
                       {"height", s.height()},
                       {"focal_px", s.focal_px},
                       {"filled_depth_pixels", s.filled_pixels}};
    fields["inputs"] = InputsJson(Inputs());
    fields["timings_ms"] = {
        {"scene_load", load_ms}, {"bvh_build", tracer.build_ms()}, {"trace", st.trace_ms}};
    WriteImageWithSidecar(output, image, true, Sidecar(fields), !no_sidecar);
    Info(
        "lgtsim: %dx%d, %d planes, %s sampling, %d rays/pixel, %s: %lld rays in %.1f ms, "
        "%.2f Mrays/s (BVH %.1f ms, %lld rectangles) -> %s\n",
        image.cols, image.rows, tracer.planes().count(), Name(settings.sampling), st.rays_per_pixel,
        Name(settings.method), static_cast<long long>(st.rays), st.trace_ms, st.rays_per_s * 1e-6,
        tracer.build_ms(), static_cast<long long>(tracer.rectangle_count()), output.c_str());
    if (stats) {
      std::printf(
          "rays %lld\nrays_per_pixel %d\nplanes %d\nrectangles %lld\nbuild_ms %.3f\ntrace_ms %.3f\n"
          "rays_per_s %.0f\nguard_checks %lld\ncorrections %lld\n",
          static_cast<long long>(st.rays), st.rays_per_pixel, tracer.planes().count(),
          static_cast<long long>(tracer.rectangle_count()), tracer.build_ms() + st.build_ms, st.trace_ms,
          st.rays_per_s, static_cast<long long>(st.guard_checks), static_cast<long long>(st.corrections));
    }
  }
};

}  // namespace

void AddTraceCommand(CLI::App& app) {
  auto cmd = std::make_shared<TraceCommand>();
  CLI::App* sub = app.add_subcommand(
      "trace",
      "Simulate the view through an eye by distributed ray tracing (Embree) over the same depth planes as "
      "render. --sampling grid shoots the tree's rays (the same image as render --gather tree); stratified "
      "converges to the continuous pupil; --reconstruction linear --plane-merge 0.5 --match-spread "
      "converges to the default render's model (with --lattice N, render --lattice N's). Writes PNG (8-bit "
      "sRGB), JPEG, or EXR/TIFF/PFM (linear "
      "float) by extension.");
  AddSceneOptions(sub, cmd->scene);
  AddEyeOptions(sub, cmd->eye);
  AddRenderOptions(sub, cmd->model);
  sub->add_option("--sampling", cmd->sampling,
                  "pupil samples: the tree's grid (--rays) or stratified (--spp)")
      ->check(CLI::IsMember({"grid", "stratified"}))
      ->capture_default_str()
      ->group("Model");
  sub->add_option_function<int>(
         "--spp",
         [cmd](int n) {
           cmd->spp = n;
           cmd->spp_given = true;
         },
         "stratified samples per pixel (>= 1) [default: 256]")
      ->check(WholeInRange(1, kMaxPupilRays))
      ->group("Model");
  sub->add_option("--seed", cmd->seed, "seed of the stratified samples")
      ->check(WholeInRange(0, kMaxSeed))
      ->capture_default_str()
      ->group("Model");
  AddTraceModelOptions(sub, cmd->trace_model);
  sub->add_option(
         "--method", cmd->method,
         "Embree query: packet16 (rtcIntersect16), single (rtcIntersect1), filter (rtcIntersect1 over "
         "full planes with a filter function: the plain baseline)")
      ->check(CLI::IsMember({"packet16", "single", "filter"}))
      ->capture_default_str()
      ->group("Model");
  sub->add_option("-o,--output", cmd->output, "output image (.png, .jpg, .exr, .tif, .pfm, .npy)")
      ->required();
  AddSidecarOptions(sub, cmd->from_sidecar, cmd->no_sidecar);
  sub->add_flag("--stats", cmd->stats, "print rays, times, rays/s and guard-band checks on stdout");
  AddThreadsOption(sub, cmd->threads);
  sub->callback([cmd, sub] { cmd->Run(*sub); });
}

}  // namespace lgtsim::cli
