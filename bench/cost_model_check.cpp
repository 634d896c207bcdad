// The cost model against measured renders (view/cost_budget.h): for each
// size, gather and largest blur (the relaxed myope of `bench --blur-sweep`,
// whose far plane blurs by the target), the estimate for one thread beside
// the render's CPU time on one thread and its peak memory. Each case runs
// in a child process limited to one TBB thread, so its process CPU time is
// the render's own however loaded the machine is, and its peak resident set
// (VmHWM, reset through /proc/self/clear_refs) less the resident set before
// the render is the render's memory. Prints a table, the load average
// before and after, and writes JSON and a markdown table.
//   build/bench/cost_model_check [--sizes 1,2,4] [--blurs 1,3,10,30,100]
//       [--json reports/data/cost_model.json] [--md reports/cost_model.md] [SCENE_DIR]
#include <malloc.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "core/scene.h"
#include "core/threads.h"
#include "lgt/render.h"
#include "view/cost_budget.h"

namespace {

using namespace lgtsim;

struct Case {
  int upscale;
  double blur_px;
  GatherModel model;
  int planes = 14, rays = 314, lattice = 0;  // the CLI's defaults (lattice 0: auto)
  double sphere_D = 0, pupil_mm = 4;         // --case: this eye (blur_px 0)
  bool measure = true;
  cv::Rect crop = {};  // a window of the image (cases too slow to render whole)
};

struct Measured {
  double cpu_s = -1, wall_s = -1, peak_bytes = -1, build_ms = 0, gather_ms = 0;
};

double Clock(clockid_t id) {
  timespec t{};
  clock_gettime(id, &t);
  return t.tv_sec + 1e-9 * t.tv_nsec;
}

// kB of a line of /proc/self/status ("VmRSS:", "VmHWM:").
double StatusKb(const char* key) {
  std::ifstream in("/proc/self/status");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind(key, 0) == 0) return std::atof(line.c_str() + std::string(key).size());
  return -1;
}

std::string LoadAverage() {
  std::ifstream in("/proc/loadavg");
  std::string a, b, c;
  in >> a >> b >> c;
  return a + " " + b + " " + c;
}

Eye EyeFor(const RgbdScene& scene, const Case& c) {
  double z_min, z_max;
  cv::minMaxLoc(scene.depth_m, &z_min, &z_max);
  Eye e;
  e.pupil_mm = c.pupil_mm;
  e.refraction.sphere_D =
      c.blur_px > 0 ? 1 / z_max + c.blur_px / (scene.focal_px * e.pupil_mm * 1e-3) : c.sphere_D;
  return e;
}

// --case GATHER,PLANES,RAYS,LATTICE,SPHERE,PUPIL,UPSCALE[,estimate]: one case
// of any eye; "estimate" prints the estimate without rendering.
Case ParseCase(const std::string& text) {
  std::stringstream in(text);
  std::string g, rest;
  std::getline(in, g, ',');
  Case c{1, 0, g == "tree" ? GatherModel::kTree : GatherModel::kFootprint};
  char flag[16] = "";
  std::sscanf(text.c_str() + g.size(), ",%d,%d,%d,%lf,%lf,%d,%15s", &c.planes, &c.rays, &c.lattice,
              &c.sphere_D, &c.pupil_mm, &c.upscale, flag);
  c.measure = std::string(flag) != "estimate";
  return c;
}

RenderSettings SettingsFor(const Case& c) {
  RenderSettings s;
  s.model = c.model;
  s.planes = c.planes;
  s.rays = c.rays;
  s.lattice_radius = c.lattice;
  s.window = c.crop;
  return s;
}

// One render in a child process on one thread.
Measured Measure(const RgbdScene& scene, const Eye& eye, const RenderSettings& s) {
  int fd[2];
  if (pipe(fd) != 0) return {};
  const pid_t pid = fork();
  if (pid == 0) {
    close(fd[0]);
    SetThreadCount(1);
    malloc_trim(0);  // the parent's freed heap would otherwise hold pages the render reuses unseen
    { std::ofstream("/proc/self/clear_refs") << "5"; }  // reset VmHWM to the current RSS
    const double rss0 = StatusKb("VmRSS:") * 1024;
    const double c0 = Clock(CLOCK_PROCESS_CPUTIME_ID), w0 = Clock(CLOCK_MONOTONIC);
    const RenderResult r = Render(scene, eye, s);
    Measured m{Clock(CLOCK_PROCESS_CPUTIME_ID) - c0, Clock(CLOCK_MONOTONIC) - w0,
               StatusKb("VmHWM:") * 1024 - rss0, r.build_ms, r.gather_ms};
    if (r.image.empty()) m.cpu_s = -1;
    [[maybe_unused]] const ssize_t n = write(fd[1], &m, sizeof m);
    _exit(0);
  }
  close(fd[1]);
  Measured m;
  if (read(fd[0], &m, sizeof m) != ssize_t(sizeof m)) m = {};
  close(fd[0]);
  int status = 0;
  waitpid(pid, &status, 0);
  return m;
}

std::vector<double> ParseList(const std::string& text) {
  std::vector<double> v;
  std::stringstream in(text);
  std::string item;
  while (std::getline(in, item, ',')) v.push_back(std::atof(item.c_str()));
  return v;
}

std::vector<Case> Cases(const std::vector<double>& sizes, const std::vector<double>& blurs) {
  std::vector<Case> cases;
  for (double f : sizes)
    for (GatherModel m : {GatherModel::kFootprint, GatherModel::kTree})
      for (double b : blurs) cases.push_back({int(f), b, m});
  // The rays, lattice and planes the budget scales with, at the first size.
  const int f = int(sizes.front());
  cases.push_back({f, 30, GatherModel::kFootprint, 14, 314, 16});
  cases.push_back({f, 30, GatherModel::kFootprint, 64, 314, 0});
  cases.push_back({f, 30, GatherModel::kTree, 14, 4096, 0});
  cases.push_back({f, 10, GatherModel::kTree, 64, 1024, 0});
  cases.push_back({f, 24, GatherModel::kTree, 255, 15600, 0});
  // Many plane groups, their steps beyond the cache: 30 D at 12 mm (358 px),
  // 3 D at 8 mm and lattice 64 (on a window: about 100 s whole); a tree of
  // 1,048,576 rays x 255 planes (its build alone 37 s).
  cases.push_back({f, 0, GatherModel::kFootprint, 14, 314, 48, 30, 12});
  cases.push_back({f, 0, GatherModel::kFootprint, 14, 314, 64, 3, 8, true, {200, 150, 256, 128}});
  cases.push_back({f, 0, GatherModel::kTree, 255, 1048576, 0, 3, 8, true, {200, 150, 128, 64}});
  return cases;
}

std::string Settings(const Case& c) {
  char buf[96];
  if (c.model == GatherModel::kTree)
    std::snprintf(buf, sizeof buf, "%d planes, %d rays", c.planes, c.rays);
  else if (c.lattice > 0)
    std::snprintf(buf, sizeof buf, "%d planes, lattice %d", c.planes, c.lattice);
  else
    std::snprintf(buf, sizeof buf, "%d planes, lattice auto", c.planes);
  std::string text = buf;
  if (c.blur_px <= 0) {
    std::snprintf(buf, sizeof buf, " at %g D, %g mm", c.sphere_D, c.pupil_mm);
    text += buf;
  }
  if (!c.crop.empty()) {
    std::snprintf(buf, sizeof buf, ", %dx%d crop", c.crop.width, c.crop.height);
    text += buf;
  }
  return text;
}

// What the estimate counts, for fitting its rates.
nlohmann::json Features(const RgbdScene& scene, const Eye& eye, const RenderSettings& s) {
  const PlaneStack stack = MakePlaneStack(scene, s.planes);
  std::vector<int> hist(s.planes, 0);
  for (int y = 0; y < stack.index.rows; ++y)
    for (int x = 0; x < stack.index.cols; ++x) hist[stack.index.at<uchar>(y, x)]++;
  nlohmann::json j{{"plane_histogram", hist}};
  if (s.model == GatherModel::kTree) {
    const TreeWork t = CountTreeWork(s, stack, scene, eye);
    j.update({{"visits", t.visits}, {"runs", t.runs}, {"counted", t.counted}});
  } else {
    const FootprintRays r =
        FootprintRaysFor(eye, stack.planes, scene.focal_px, s.lattice_radius, s.plane_merge_px);
    const FootprintWork w = CountFootprintWork(r, scene.color.size());
    j.update({{"cells", w.cells},
              {"groups", w.groups},
              {"max_level", r.max_level()},
              {"whole_taps", w.whole_taps},
              {"base_taps", w.base_taps},
              {"level_taps", w.level_taps},
              {"plane_levels", w.plane_levels},
              {"colour_levels", w.colour_levels},
              {"padded_pixels", w.padded_pixels}});
  }
  return j;
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<Case> only;
  std::string dir = LGTSIM_SCENE_DIR, json_path, md_path, sizes = "1,2,4", blurs = "1,3,10,30,100";
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() { return i + 1 < argc ? std::string(argv[++i]) : std::string(); };
    if (a == "--sizes")
      sizes = next();
    else if (a == "--blurs")
      blurs = next();
    else if (a == "--json")
      json_path = next();
    else if (a == "--case")
      only.push_back(ParseCase(next()));
    else if (a == "--md")
      md_path = next();
    else
      dir = a;
  }
  const std::string load_before = LoadAverage();
  std::printf(
      "cost model check: one TBB thread per render, time = the render's process CPU time; "
      "estimate for one thread\nload average before: %s\n",
      load_before.c_str());
  std::printf("%-10s %-9s %6s %-44s %9s %9s %6s %8s %8s %6s\n", "size", "gather", "blur", "settings", "est s",
              "cpu s", "ratio", "est MB", "peak MB", "ratio");
  const RgbdScene base = LoadMiddlebury(dir);
  nlohmann::json rows = nlohmann::json::array();
  RgbdScene scene;
  int scene_upscale = 0;
  for (const Case& c : only.empty() ? Cases(ParseList(sizes), ParseList(blurs)) : only) {
    if (c.upscale != scene_upscale) scene = Upscale(base, scene_upscale = c.upscale);
    const Eye eye = EyeFor(scene, c);
    const RenderSettings s = SettingsFor(c);
    const CostEstimate e = EstimateRender(s, scene, eye, 1, 1);
    const Measured m = c.measure ? Measure(scene, eye, s) : Measured{};
    const std::string size = std::to_string(scene.width()) + "x" + std::to_string(scene.height());
    std::printf("%-10s %-9s %6.0f %-44s %9.3f %9.3f %6.2f %8.0f %8.0f %6.2f\n", size.c_str(), Name(c.model),
                c.blur_px, Settings(c).c_str(), e.seconds, m.cpu_s, e.seconds / m.cpu_s, e.bytes / 1e6,
                m.peak_bytes / 1e6, e.bytes / m.peak_bytes);
    std::fflush(stdout);
    rows.push_back({{"size", size},
                    {"gather", Name(c.model)},
                    {"blur_px", c.blur_px},
                    {"sphere_D", eye.refraction.sphere_D},
                    {"pupil_mm", eye.pupil_mm},
                    {"settings", Settings(c)},
                    {"estimate_s", e.seconds},
                    {"cpu_s", m.cpu_s},
                    {"wall_s", m.wall_s},
                    {"build_ms", m.build_ms},
                    {"gather_ms", m.gather_ms},
                    {"features", Features(scene, eye, s)},
                    {"time_ratio", e.seconds / m.cpu_s},
                    {"estimate_bytes", e.bytes},
                    {"peak_bytes", m.peak_bytes},
                    {"memory_ratio", e.bytes / m.peak_bytes}});
  }
  const std::string load_after = LoadAverage();
  std::printf("load average after: %s\n", load_after.c_str());
  double worst = 1, worst_mem = 1;
  for (const auto& r : rows) {
    const double t = r["time_ratio"], b = r["memory_ratio"];
    worst = std::max({worst, t, 1 / t});
    worst_mem = std::max({worst_mem, b, 1 / b});
  }
  std::printf("largest factor between estimate and measurement: time %.2f, memory %.2f\n", worst, worst_mem);
  if (!json_path.empty()) {
    const nlohmann::json out{{"timing", "process CPU time of a child rendering on one TBB thread"},
                             {"estimate", "EstimateRender for one thread"},
                             {"memory", "peak resident set (VmHWM) less the resident set before the render"},
                             {"load_average_before", load_before},
                             {"load_average_after", load_after},
                             {"largest_time_factor", worst},
                             {"largest_memory_factor", worst_mem},
                             {"cases", rows}};
    std::ofstream(json_path) << out.dump(1) << "\n";
  }
  if (!md_path.empty()) {
    std::ofstream md(md_path);
    md << "# The cost model against measured renders\n\n"
       << "`build/bench/cost_model_check --json reports/data/cost_model.json --md reports/cost_model.md`: "
       << "Motorcycle and its 2x and 4x upscales, the relaxed myope whose far plane blurs by the given "
       << "diameter (pupil 4 mm). Each render runs in its own process on one TBB thread; *CPU s* is its "
       << "process CPU time, *estimate s* the budget's estimate for one thread (view/cost_budget.h), "
       << "*peak MB* the resident set's peak less that before the render. Load average " << load_before
       << " before, " << load_after << " after (2 cores). Largest factor between estimate and measurement: "
       << "time " << std::to_string(worst).substr(0, 4) << ", memory "
       << std::to_string(worst_mem).substr(0, 4)
       << ".\n\n| size | gather | blur px | settings | estimate s | CPU s | ratio | estimate MB | peak MB | "
          "ratio |\n"
       << "|---|---|---:|---|---:|---:|---:|---:|---:|---:|\n";
    for (const auto& r : rows) {
      char line[256];
      std::snprintf(line, sizeof line, "| %s | %s | %.0f | %s | %.3f | %.3f | %.2f | %.0f | %.0f | %.2f |\n",
                    r["size"].get<std::string>().c_str(), r["gather"].get<std::string>().c_str(),
                    r["blur_px"].get<double>(), r["settings"].get<std::string>().c_str(),
                    r["estimate_s"].get<double>(), r["cpu_s"].get<double>(), r["time_ratio"].get<double>(),
                    r["estimate_bytes"].get<double>() / 1e6, r["peak_bytes"].get<double>() / 1e6,
                    r["memory_ratio"].get<double>());
      md << line;
    }
  }
  return 0;
}
