// lgtsim bench: speed against accuracy, measured side by side in one run
// (issue 4): the tree (build, gather), the Embree ray tracer at 1, 2, 4, ...
// samples per pixel, and the layered-convolution baseline, each timed on the
// full frame and scored (SSIM, PSNR) against a converged stratified
// reference of the same plane stack on a crop. Prints a table; --json writes
// the same figures.
#include <sys/resource.h>

#include <tbb/info.h>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <iomanip>
#include <memory>
#include <nlohmann/json.hpp>
#include <sstream>

#include "app/blur_sweep.h"
#include "app/cli_options.h"
#include "app/commands.h"
#include "app/messages.h"
#include "core/error.h"
#include "core/image.h"
#include "core/statistics.h"
#include "core/text_io.h"
#include "lgt/layered_convolution.h"
#include "lgt/render.h"
#include "raytrace/plane_stack_tracer.h"
#include "validate/metrics.h"

namespace lgtsim::cli {

namespace {

using Clock = std::chrono::steady_clock;
double Ms(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

double PeakRssMb() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_maxrss / 1024.0;  // Linux: kilobytes
}

struct BenchCommand {
  SceneArgs scene;
  EyeArgs eye;
  RenderArgs model;
  std::vector<int> sizes{1};
  int runs = 5, max_spp = 64, reference_spp = 1024, threads = 0;
  uint64_t seed = 1;
  std::string crop, json_path;
  bool blur_sweep = false;
  std::vector<double> blurs{1, 3, 10, 30, 100};
  CLI::Option* reference_spp_option = nullptr;

  void RunBlurSweep(const RgbdScene& s) const {
    BlurSweepOptions o;
    o.sizes = sizes;
    o.blurs_px = blurs;
    EyeNotes notes;
    o.pupil_mm = MakeEye(eye, &notes).pupil_mm;
    o.runs = runs;
    o.seed = seed;
    if (reference_spp_option->count() > 0) o.reference_spp = reference_spp;
    const nlohmann::json sweep = BlurSweep(s, o);
    PrintBlurSweep(sweep);
    if (!json_path.empty()) WriteTextFile(json_path, sweep.dump(2) + "\n");
  }

  // The ray tracer at 1, 2, 4, ... spp on the full frame, scored on the
  // window by `score`; `ms_per_spp` receives the 1-spp time.
  template <class Score>
  nlohmann::json TraceSweep(PlaneStackTracer& tracer, const Eye& e, const RenderSettings& settings,
                            const Score& score, double& ms_per_spp) const {
    nlohmann::json rt = nlohmann::json::array();
    for (int spp = 1; spp <= max_spp; spp *= 2) {
      TraceSettings t;
      t.planes = settings.planes;
      t.sampling = PupilSampling::kStratified;
      t.spp = spp;
      t.seed = seed;
      t.mix_encoded = settings.mix_encoded;
      TraceStats stats;
      const cv::Mat img = tracer.Trace(e, t, &stats);
      const ImageComparison c = score(img);
      if (spp == 1) ms_per_spp = stats.trace_ms;
      rt.push_back({{"spp", spp},
                    {"ms", stats.trace_ms},
                    {"rays_per_s", stats.rays_per_s},
                    {"ssim", c.ssim},
                    {"psnr", JsonNumber(c.psnr)}});
      Info("bench: ray tracer %3d spp: %9.1f ms, %.1f Mrays/s, SSIM %.4f\n", spp, stats.trace_ms,
           stats.rays_per_s * 1e-6, c.ssim);
    }
    return rt;
  }

  nlohmann::json RunSize(const RgbdScene& base, int factor, const Eye& e) const {
    const RgbdScene s = Upscale(base, factor);
    RenderSettings settings = MakeRenderSettings(model, s, &e);
    Require(settings.window.empty(), "bench times the full frame; use --accuracy-crop for the scored window");
    // The scored window: --accuracy-crop at size 1, scaled with the image; default a
    // centred 160x120 (x factor) window with the motorcycle's depth edges.
    cv::Rect win;
    if (!crop.empty()) {
      const cv::Rect c = ParseCrop(crop, base.color.size(), "--accuracy-crop");
      win = {c.x * factor, c.y * factor, c.width * factor, c.height * factor};
    } else {
      const int w = std::min(160, base.width()) * factor, h = std::min(120, base.height()) * factor;
      win = {(s.width() - w) / 2, (s.height() - h) / 2, w, h};
    }
    Info("bench: %dx%d (x%d), %d planes, %d rays requested, scored window %d,%d,%d,%d\n", s.width(),
         s.height(), factor, settings.planes, settings.rays, win.x, win.y, win.width, win.height);
    // Tree: build (median of many), gather (median of `runs` warm runs).
    const PlaneStack stack = MakePlaneStack(s, settings.planes);
    const DepthPlanes& planes = stack.planes;
    const PupilGrid grid = MakePupilGrid(settings.rays);
    std::vector<double> build;
    LightGatheringTree tree;
    for (int i = 0; i < 51; ++i) {
      Eye refocus = e;  // a focus change: the tree is rebuilt from scratch
      refocus.accommodation_D = e.accommodation_D + 0.01 * (i % 2);
      const auto t0 = Clock::now();
      tree = BuildTree(i % 2 ? refocus : e, grid, planes, s.focal_px);
      build.push_back(Ms(t0));
    }
    tree = BuildTree(e, grid, planes, s.focal_px);
    const cv::Mat source = settings.mix_encoded ? LinearToSrgb(s.color) : s.color;
    cv::Mat tree_image = Gather(tree, source, stack);  // warm-up
    std::vector<double> gather;
    for (int i = 0; i < runs; ++i) {
      const auto t0 = Clock::now();
      tree_image = Gather(tree, source, stack);
      gather.push_back(Ms(t0));
    }
    if (settings.mix_encoded) tree_image = SrgbToLinear(tree_image);
    const double gather_ms = Median(gather);
    Info("bench: tree %d nodes, build %.3f ms, gather %.2f ms\n", tree.node_count(), Median(build),
         gather_ms);

    // The converged reference on the scored window.
    PlaneStackTracer tracer(s, stack);
    TraceSettings ref;
    ref.planes = settings.planes;
    ref.sampling = PupilSampling::kStratified;
    ref.spp = reference_spp;
    ref.seed = seed + 1000;  // independent of the timed runs' samples
    ref.window = win;
    ref.mix_encoded = settings.mix_encoded;
    Info("bench: reference, %d spp stratified on the window...\n", reference_spp);
    const cv::Mat reference = EncodeEightBit(tracer.Trace(e, ref));
    auto score = [&](const cv::Mat& full) { return Compare(reference, EncodeEightBit(full(win))); };

    const ImageComparison tree_score = score(tree_image);
    // The default footprint gather, scored against the trace of its model
    // on the same window.
    RenderSettings fp_settings = settings;
    fp_settings.model = GatherModel::kFootprint;
    RenderResult fp = Render(s, e, fp_settings);  // warm-up
    std::vector<double> fp_gather, fp_build;
    for (int i = 0; i < runs; ++i) {
      fp = Render(s, e, fp_settings);
      fp_gather.push_back(fp.gather_ms);
      fp_build.push_back(fp.build_ms);
    }
    // A new eye on a kept scene (a viewer's frame): the Renderer keeps the
    // eye-independent pyramid, so only the rays and the gather are paid.
    // The eyes alternate by 1e-3 D, which leaves the pyramid's planes as they are.
    std::vector<double> fp_new_eye;
    {
      Renderer renderer(s, fp_settings);
      renderer.Render(e);
      for (int i = 0; i < runs; ++i) {
        Eye other = e;
        other.refraction.sphere_D += i % 2 == 0 ? 1e-3 : 0;
        const RenderResult r = renderer.Render(other);
        fp_new_eye.push_back(r.build_ms + r.gather_ms);
      }
    }
    // The footprint gather's model without its approximations: linear
    // reconstruction with the default's spread match (trace --match-spread).
    ref.reconstruction = Reconstruction::kLinear;
    ref.crossing_scale = fp.footprints.crossing_scale;
    const cv::Mat matched_reference = EncodeEightBit(tracer.Trace(e, ref));
    const ImageComparison fp_score = Compare(matched_reference, EncodeEightBit(fp.image(win)));
    Info("bench: footprint gather %d cells, build %.2f ms, gather %.2f ms\n", fp.ray_count, Median(fp_build),
         Median(fp_gather));
    nlohmann::json out = {{"width", s.width()},
                          {"height", s.height()},
                          {"upscale", factor},
                          {"lgt",
                           {{"build_ms", Median(build)},
                            {"gather_ms", gather_ms},
                            {"gather_runs_ms", gather},
                            {"rays", tree.ray_count},
                            {"planes", tree.plane_count},
                            {"nodes", tree.node_count()},
                            {"ssim", tree_score.ssim},
                            {"psnr", JsonNumber(tree_score.psnr)}}},
                          {"footprint",
                           {{"build_ms", Median(fp_build)},
                            {"gather_ms", Median(fp_gather)},
                            {"new_eye_ms", Median(fp_new_eye)},
                            {"cells", fp.ray_count},
                            {"lattice_radius", fp.footprints.radius_steps},
                            {"ssim", fp_score.ssim},
                            {"psnr", JsonNumber(fp_score.psnr)},
                            {"reference", "stratified, linear reconstruction, spread match"}}},
                          {"reference",
                           {{"spp", reference_spp},
                            {"sampling", "stratified"},
                            {"window", {win.x, win.y, win.width, win.height}}}}};

    double ms_per_spp = 0;
    out["raytrace"] = TraceSweep(tracer, e, settings, score, ms_per_spp);
    // Layered convolution.
    const auto t0 = Clock::now();
    cv::Mat layered = RenderLayered(source, stack, e, grid, s.focal_px);
    const double layered_ms = Ms(t0);
    if (settings.mix_encoded) layered = SrgbToLinear(layered);
    const ImageComparison lc = score(layered);
    out["layered"] = {{"ms", layered_ms}, {"ssim", lc.ssim}, {"psnr", JsonNumber(lc.psnr)}};
    // Equal time: spp the tracer affords in the tree's gather time (1-spp time as the unit).
    const double equal = gather_ms / ms_per_spp;
    out["equal_time_spp"] = equal;
    out["tree_over_raytrace_ratio"] = tree.ray_count / equal;
    out["footprint_over_one_spp"] = (Median(fp_build) + Median(fp_gather)) / ms_per_spp;
    out["footprint_new_eye_over_one_spp"] = Median(fp_new_eye) / ms_per_spp;
    out["peak_rss_mb"] = PeakRssMb();
    return out;
  }

  void Print(const nlohmann::json& r) const {
    auto psnr = [](const nlohmann::json& v) {
      std::ostringstream s;
      if (v.is_string())
        s << "inf";
      else
        s << std::fixed << std::setprecision(2) << v.get<double>();
      return s.str();
    };
    std::printf(
        "\n%dx%d, %d planes, %d tree rays, %d threads; accuracy vs %d-spp stratified reference on window "
        "[%d,%d,%d,%d]\n",
        r["width"].get<int>(), r["height"].get<int>(), r["lgt"]["planes"].get<int>(),
        r["lgt"]["rays"].get<int>(), r["threads"].get<int>(), r["reference"]["spp"].get<int>(),
        r["reference"]["window"][0].get<int>(), r["reference"]["window"][1].get<int>(),
        r["reference"]["window"][2].get<int>(), r["reference"]["window"][3].get<int>());
    std::printf("%-28s %12s %8s %9s\n", "method", "ms/frame", "SSIM", "PSNR dB");
    std::printf("%-28s %12.3f %8s %9s\n", "tree build", r["lgt"]["build_ms"].get<double>(), "", "");
    std::printf("%-28s %12.2f %8.4f %9s\n",
                ("tree gather (" + std::to_string(r["lgt"]["rays"].get<int>()) + " spp)").c_str(),
                r["lgt"]["gather_ms"].get<double>(), r["lgt"]["ssim"].get<double>(),
                psnr(r["lgt"]["psnr"]).c_str());
    for (const auto& t : r["raytrace"])
      std::printf("%-28s %12.2f %8.4f %9s\n",
                  ("ray tracer " + std::to_string(t["spp"].get<int>()) + " spp").c_str(),
                  t["ms"].get<double>(), t["ssim"].get<double>(), psnr(t["psnr"]).c_str());
    std::printf(
        "%-28s %12.2f %8.4f %9s\n",
        ("footprint gather (" + std::to_string(r["footprint"]["cells"].get<int>()) + " cells)").c_str(),
        r["footprint"]["build_ms"].get<double>() + r["footprint"]["gather_ms"].get<double>(),
        r["footprint"]["ssim"].get<double>(), psnr(r["footprint"]["psnr"]).c_str());
    std::printf("%-28s %12.2f %8.4f %9s\n", "layered convolution", r["layered"]["ms"].get<double>(),
                r["layered"]["ssim"].get<double>(), psnr(r["layered"]["psnr"]).c_str());
    std::printf(
        "equal time: the ray tracer traces %.2f spp in the tree's gather time; tree/ray-tracer samples = "
        "%.1fx (paper: 314/2 = 157x)\n",
        r["equal_time_spp"].get<double>(), r["tree_over_raytrace_ratio"].get<double>());
    std::printf(
        "footprint gather (build + gather) = %.3f of the 1-spp trace's time (scored against the "
        "linear-reconstruction trace with its spread match); a new eye with the scene's pyramid kept (a "
        "viewer's frame): %.1f ms = "
        "%.3f of it (1-spp trace %.1f ms)\n",
        r["footprint_over_one_spp"].get<double>(), r["footprint"]["new_eye_ms"].get<double>(),
        r["footprint_new_eye_over_one_spp"].get<double>(), r["raytrace"][0]["ms"].get<double>());
    std::printf("peak RSS %.0f MB\n", r["peak_rss_mb"].get<double>());
  }

  void Run() const {
    if (!json_path.empty()) RequireWritableTextPath(json_path);
    RequireDistinctFiles(
        {{"--json", json_path}},
        {{"--color", scene.color_path},
         {"--depth", scene.depth_path},
         {"--scene calib.txt", scene.scene_dir.empty() ? "" : scene.scene_dir + "/calib.txt"}});
    Require(runs >= 1, "--runs must be >= 1");
    Require(max_spp >= 1 && reference_spp >= 1, "--max-spp and --reference-spp must be >= 1");
    for (int f : sizes) Require(f >= 1 && f <= 4, "--sizes takes upscale factors 1..4");
    const ThreadLimit limit(threads);
    if (blur_sweep) {
      for (double b : blurs)
        Require(std::isfinite(b) && b > 0 && b <= 400, "--blurs takes diameters in (0, 400] px");
      return RunBlurSweep(LoadScene(scene));
    }
    EyeNotes notes;
    const Eye e = MakeEye(eye, &notes);
    const RgbdScene s = SceneForEye(LoadScene(scene), notes);
    double rays = 0;  // the ray tracer at 1, 2, 4, ... max_spp samples on each full frame
    for (int f : sizes) rays += 2.0 * max_spp * s.width() * f * s.height() * f;
    RequireFeasible("bench's ray tracer up to --max-spp " + std::to_string(max_spp), rays,
                    kTraceRaysPerSecond, kMaxRunSeconds, "lower --max-spp or --sizes");
    nlohmann::json all = nlohmann::json::array();
    for (int f : sizes) {
      nlohmann::json r = RunSize(s, f, e);
      r["threads"] = threads > 0 ? threads : tbb::info::default_concurrency();
      r["eye"] = {{"sphere", e.refraction.sphere_D},
                  {"cylinder", e.refraction.cylinder_D},
                  {"axis", e.refraction.axis_deg},
                  {"pupil_mm", e.pupil_mm},
                  {"accommodation", e.accommodation_D}};
      if (notes.focus) {
        r["eye"]["target_defocus_D"] = notes.focus->target_defocus_D;
        r["eye"]["target_reached"] = notes.focus->reached();
      }
      Print(r);
      all.push_back(r);
    }
    if (!json_path.empty()) {
      const nlohmann::json doc = all.size() == 1 ? all[0] : nlohmann::json{{"sizes", all}};
      WriteTextFile(json_path, doc.dump(2) + "\n");  // atomic: no partial file
    }
  }
};

}  // namespace

void AddBenchCommand(CLI::App& app) {
  auto cmd = std::make_shared<BenchCommand>();
  CLI::App* sub = app.add_subcommand(
      "bench",
      "Speed against accuracy, measured in one run: tree build and gather, the Embree ray tracer at 1..N spp "
      "and "
      "layered convolution, timed on the full frame and scored against a converged stratified reference.");
  AddSceneOptions(sub, cmd->scene);
  AddEyeOptions(sub, cmd->eye);
  AddRenderOptions(sub, cmd->model);
  sub->add_option("--sizes", cmd->sizes,
                  "upscale factors to bench (2: Motorcycle 1482x1000 stands in for the paper's 1440x990)")
      ->delimiter(',')
      ->check(WholeInRange(1, 4))
      ->capture_default_str();
  sub->add_option("--runs", cmd->runs, "warm gather runs (the median is reported)")
      ->check(WholeInRange(1, 1000))
      ->capture_default_str();
  sub->add_option("--max-spp", cmd->max_spp, "ray tracer: 1, 2, 4, ... up to this many samples per pixel")
      ->check(WholeInRange(1, kMaxPupilRays))
      ->capture_default_str();
  cmd->reference_spp_option =
      sub->add_option("--reference-spp", cmd->reference_spp,
                      "stratified samples per pixel of the reference [--blur-sweep: 4096]")
          ->check(WholeInRange(1, kMaxPupilRays))
          ->capture_default_str();
  sub->add_flag(
      "--blur-sweep", cmd->blur_sweep,
      "time and score every method over the largest blur (--blurs) at each of --sizes, against "
      "converged traces on windows across depth edges (the eye's pupil; the sphere is set per point)");
  sub->add_option("--blurs", cmd->blurs, "--blur-sweep: largest blur diameters, pixels at each size")
      ->delimiter(',')
      ->capture_default_str();
  sub->add_option("--accuracy-crop", cmd->crop, "scored window X,Y,W,H at size 1 [default: centred 160x120]");
  sub->add_option("--seed", cmd->seed, "seed of the stratified samples")
      ->check(WholeInRange(0, kMaxSeed))
      ->capture_default_str();
  sub->add_option("--json", cmd->json_path, "also write the figures as JSON");
  AddThreadsOption(sub, cmd->threads);
  sub->callback([cmd] { cmd->Run(); });
}

}  // namespace lgtsim::cli
