// lgtsim study: where each method fails. Error against a reference while one
// thing varies (planes, pupil-grid rays, pupil size, defocus, depth scale),
// the error concentrated in a band around depth edges and on filled
// unknown-depth pixels (tree, layered convolution, ray tracer at low spp),
// and the ray tracer's noise against its sample count. Writes CSV files to
// --out for reports/make_report.py; every row names its reference.
#include <opencv2/imgproc.hpp>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <sstream>

#include "app/cli_options.h"
#include "app/commands.h"
#include "app/messages.h"
#include "core/error.h"
#include "core/image.h"
#include "core/text_io.h"
#include "lgt/layered_convolution.h"
#include "lgt/render.h"
#include "raytrace/plane_stack_tracer.h"
#include "validate/metrics.h"

namespace lgtsim::cli {

namespace {

namespace fs = std::filesystem;

struct Score {
  double psnr, ssim, rmse;
};

// PSNR, mean SSIM and RMSE (8-bit units) over the pixels of `mask` (CV_8U,
// nonzero = in), the SSIM map's 5-pixel border left out as in Compare.
Score ScoreMasked(const cv::Mat& ref8, const cv::Mat& test8, const cv::Mat& mask) {
  CompareOptions o;
  o.want_map = true;
  const ImageComparison c = Compare(ref8, test8, o);
  double se = 0, ssim = 0;
  long n = 0, ns = 0;
  for (int y = 0; y < ref8.rows; ++y)
    for (int x = 0; x < ref8.cols; ++x) {
      if (!mask.at<uchar>(y, x)) continue;
      const cv::Vec3b a = ref8.at<cv::Vec3b>(y, x), b = test8.at<cv::Vec3b>(y, x);
      for (int ch = 0; ch < 3; ++ch) se += (double(a[ch]) - b[ch]) * (double(a[ch]) - b[ch]);
      n += 3;
      if (y >= kSsimBorder && y < ref8.rows - kSsimBorder && x >= kSsimBorder &&
          x < ref8.cols - kSsimBorder) {
        const cv::Vec3d m = c.ssim_map.at<cv::Vec3d>(y, x);
        ssim += (m[0] + m[1] + m[2]) / 3;
        ++ns;
      }
    }
  const double mse = n ? se / n : 0;
  return {mse > 0 ? 10 * std::log10(255.0 * 255.0 / mse) : INFINITY, ns ? ssim / ns : 1.0, std::sqrt(mse)};
}

std::string Num(double v) {
  if (std::isinf(v)) return "inf";
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.6g", v);
  return buf;
}

// The edge band on `win`: pixels within `band_px` of a change of more than
// one plane in the plane index.
cv::Mat EdgeBand(const cv::Mat& index, int band_px, cv::Rect win) {
  cv::Mat edges = cv::Mat::zeros(index.size(), CV_8U);
  for (int y = 1; y < index.rows; ++y)
    for (int x = 1; x < index.cols; ++x)
      if (std::abs(index.at<uchar>(y, x) - index.at<uchar>(y, x - 1)) > 1 ||
          std::abs(index.at<uchar>(y, x) - index.at<uchar>(y - 1, x)) > 1)
        edges.at<uchar>(y, x) = 255;
  cv::Mat band;
  cv::dilate(edges, band, cv::getStructuringElement(cv::MORPH_ELLIPSE, {2 * band_px + 1, 2 * band_px + 1}));
  return band(win).clone();
}

// The input's pixels of unknown depth (filled) on `win`, from a Middlebury
// folder's raw disparity; none for other scenes.
cv::Mat FilledMask(const std::string& scene_dir, cv::Size size, cv::Rect win) {
  cv::Mat filled = cv::Mat::zeros(size, CV_8U);
  if (!scene_dir.empty()) {
    const cv::Mat disp = ReadRaw((fs::path(scene_dir) / "disp0.pfm").string());
    for (int y = 0; y < disp.rows; ++y)
      for (int x = 0; x < disp.cols; ++x)
        filled.at<uchar>(y, x) = std::isfinite(disp.at<float>(y, x)) ? 0 : 255;
  }
  return filled(win).clone();
}

struct StudyCommand {
  SceneArgs scene;
  EyeArgs eye;
  std::string out_dir, window_text;
  int reference_spp = 1024, dense_radius = 40, threads = 0;

  void Run() const {
    Require(!out_dir.empty(), "--out is required");
    Require(eye.wearing.empty(), "study sweeps the bare eye: --wearing is not available here");
    const ThreadLimit limit(threads);
    const RgbdScene base = LoadScene(scene);
    const Eye e0 = MakeEye(eye);
    const cv::Rect win =
        window_text.empty()
            ? cv::Rect(std::max(0, base.width() / 2 - 160), std::max(0, base.height() / 2 - 120),
                       std::min(320, base.width()), std::min(240, base.height()))
            : ParseCrop(window_text, base.color.size(), "--window");
    fs::create_directories(out_dir);  // after the checks: a refused command creates nothing
    const cv::Mat all(win.size(), CV_8U, cv::Scalar(255));
    auto tree = [&](const RgbdScene& s, const Eye& e, int planes, int rays) {
      RenderSettings r = TreeSettings();
      r.planes = planes;
      r.rays = rays;
      r.window = win;
      return EncodeEightBit(Render(s, e, r).image);
    };
    const int dense = LatticePointsInDisc(dense_radius);
    Info("study: window %d,%d,%d,%d; dense grid %d rays\n", win.x, win.y, win.width, win.height, dense);

    // 1. Sweeps of the tree's model against a finer model of the same scene.
    std::ostringstream sweeps;
    sweeps << "sweep,value,planes,rays,reference,psnr,ssim,rmse\n";
    auto row = [&](const char* sweep, double value, int planes, int rays, const char* ref, const Score& s) {
      sweeps << sweep << "," << Num(value) << "," << planes << "," << rays << "," << ref << "," << Num(s.psnr)
             << "," << Num(s.ssim) << "," << Num(s.rmse) << "\n";
    };
    {
      Info("study: planes 1..64 against 255\n");
      const cv::Mat ref = tree(base, e0, 255, 317);
      for (int np : {1, 2, 3, 4, 6, 8, 10, 14, 20, 32, 48, 64})
        row("planes", np, np, 317, "255 planes and 317 rays", ScoreMasked(ref, tree(base, e0, np, 317), all));
    }
    {
      Info("study: pupil-grid rays against the dense grid\n");
      const cv::Mat ref = tree(base, e0, 14, dense);
      for (int n : {1, 2, 3, 4, 6, 8, 10, 12, 16, 20, 28}) {
        const int rays = LatticePointsInDisc(n);
        row("rays", rays, 14, rays, "14 planes and the dense grid",
            ScoreMasked(ref, tree(base, e0, 14, rays), all));
      }
    }
    for (double pupil : {2.0, 3.0, 4.0, 5.0, 6.0, 8.0}) {
      Info("study: pupil %.0f mm\n", pupil);
      Eye e = e0;
      e.pupil_mm = pupil;
      row("pupil_mm", pupil, 14, 317, "14 planes and the dense grid",
          ScoreMasked(tree(base, e, 14, dense), tree(base, e, 14, 317), all));
    }
    for (double S : {0.5, 1.0, 2.0, 3.0, 4.0, 6.0, 8.0}) {
      Info("study: defocus S = %.1f D\n", S);
      Eye e = e0;
      e.refraction = {S, 0, 0};
      row("sphere_D", S, 14, 317, "14 planes and the dense grid",
          ScoreMasked(tree(base, e, 14, dense), tree(base, e, 14, 317), all));
    }
    for (double k : {0.2, 0.4, 0.7, 1.0, 1.5, 2.0}) {
      Info("study: depth scale %.1f\n", k);
      RgbdScene s = base;
      s.depth_m = base.depth_m.clone();  // a copy: the scene shares its maps
      s.depth_m *= k;
      row("depth_scale", k, 14, 317, "255 planes and the dense grid",
          ScoreMasked(tree(s, e0, 255, dense), tree(s, e0, 14, 317), all));
    }
    WriteTextFile((fs::path(out_dir) / "sweeps.csv").string(), sweeps.str());

    // 2. Depth edges and filled pixels, against the converged ray tracer
    //    (stratified, `reference_spp`) of the same 14-plane stack.
    Info("study: ray-traced reference, %d spp stratified on the window...\n", reference_spp);
    PlaneStackTracer tracer(base, 14);
    TraceSettings t;
    t.planes = 14;
    t.sampling = PupilSampling::kStratified;
    t.spp = reference_spp;
    t.seed = 7;
    t.window = win;
    const cv::Mat ref = EncodeEightBit(tracer.Trace(e0, t));
    const double blur =
        base.focal_px * e0.pupil_mm * 1e-3 * std::abs(1.0 / cv::mean(base.depth_m)[0] - e0.PowerAlongAxis());
    const int band_px = std::max(2, static_cast<int>(std::ceil(blur / 2)));
    const cv::Mat band = EdgeBand(tracer.plane_index(), band_px, win);
    cv::Mat off_band;
    cv::bitwise_not(band, off_band);
    const cv::Mat filled = FilledMask(scene.scene_dir, base.color.size(), win);
    cv::Mat not_filled;
    cv::bitwise_not(filled, not_filled);
    std::ostringstream regions;
    regions << "method,region,pixels,psnr,ssim,rmse\n";
    auto region_rows = [&](const std::string& method, const cv::Mat& img) {
      for (auto [name, mask] : {std::pair<const char*, const cv::Mat*>{"edge_band", &band},
                                {"away_from_edges", &off_band},
                                {"filled_depth", &filled},
                                {"valid_depth", &not_filled},
                                {"all", &all}}) {
        const int n = cv::countNonZero(*mask);
        if (n == 0) continue;
        const Score s = ScoreMasked(ref, img, *mask);
        regions << method << "," << name << "," << n << "," << Num(s.psnr) << "," << Num(s.ssim) << ","
                << Num(s.rmse) << "\n";
      }
    };
    const cv::Mat tree_img = tree(base, e0, 14, 317);
    region_rows("tree", tree_img);
    {
      cv::Mat band_f;
      band.convertTo(band_f, CV_32F, 1.0 / 255);
      WriteImage((fs::path(out_dir) / "edge_band.png").string(), band_f, /*encode_srgb=*/false);
    }
    {
      const cv::Mat layered =
          RenderLayered(base.color, tracer.stack(), e0, MakePupilGrid(317), base.focal_px);
      region_rows("layered", EncodeEightBit(layered(win)));
    }
    // 3. The ray tracer's noise against samples per pixel.
    std::ostringstream noise;
    noise << "spp,psnr,ssim,rmse,ms\n";
    for (int spp = 1; spp <= 256; spp *= 2) {
      TraceSettings ts = t;
      ts.spp = spp;
      ts.seed = 11;
      TraceStats stats;
      const cv::Mat img = EncodeEightBit(tracer.Trace(e0, ts, &stats));
      const Score s = ScoreMasked(ref, img, all);
      noise << spp << "," << Num(s.psnr) << "," << Num(s.ssim) << "," << Num(s.rmse) << ","
            << Num(stats.trace_ms) << "\n";
      if (spp == 1 || spp == 4 || spp == 16) region_rows("raytrace_" + std::to_string(spp) + "spp", img);
      Info("study: ray tracer %d spp: RMSE %.2f\n", spp, s.rmse);
    }
    std::ostringstream meta;
    meta << "window " << win.x << "," << win.y << "," << win.width << "," << win.height << "\nreference_spp "
         << reference_spp << "\ndense_rays " << dense << "\nedge_band_px " << band_px << "\nsphere "
         << e0.refraction.sphere_D << "\ncylinder " << e0.refraction.cylinder_D << "\naxis "
         << e0.refraction.axis_deg << "\npupil_mm " << e0.pupil_mm << "\nfilled_pixels " << base.filled_pixels
         << "\n";
    // Each file is written whole (core/text_io.h), so a failed run leaves none half-done.
    WriteTextFile((fs::path(out_dir) / "regions.csv").string(), regions.str());
    WriteTextFile((fs::path(out_dir) / "raytrace_noise.csv").string(), noise.str());
    WriteTextFile((fs::path(out_dir) / "study.txt").string(), meta.str());
    Info("study: CSV files in %s\n", out_dir.c_str());
  }
};

}  // namespace

void AddStudyCommand(CLI::App& app) {
  auto cmd = std::make_shared<StudyCommand>();
  CLI::App* sub = app.add_subcommand(
      "study",
      "Where each method fails: error sweeps over planes, rays, pupil, defocus and depth scale; error at "
      "depth edges and filled depth; ray-tracer noise. Writes CSV files for the report.");
  AddSceneOptions(sub, cmd->scene);
  AddEyeOptions(sub, cmd->eye);
  sub->add_option("--out", cmd->out_dir, "output folder for the CSV files")->required();
  sub->add_option("--window", cmd->window_text, "scored window X,Y,W,H [default: centred 320x240]");
  sub->add_option("--reference-spp", cmd->reference_spp, "stratified samples of the ray-traced reference")
      ->check(WholeInRange(1, kMaxPupilRays))
      ->capture_default_str();
  sub->add_option("--dense-radius", cmd->dense_radius,
                  "pupil-grid radius (lattice steps) of the dense reference")
      ->check(WholeInRange(1, 578))
      ->capture_default_str();
  AddThreadsOption(sub, cmd->threads);
  sub->callback([cmd] { cmd->Run(); });
}

}  // namespace lgtsim::cli
