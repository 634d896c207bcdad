// The viewer's frame rate without the network and the browser: the frame
// loop of `lgtsim view` (app/viewer/view_session.h) fed a new sphere every
// 2 ms, faster than frames, each frame acknowledged at once (an instant
// reader), serial (render then encode, on one thread, at most 2 frames in
// flight: the loop before pipelining) against pipelined (the encode of frame
// n beside the render of frame n+1, at most 3), alternating runs in one
// process so both see the same load. Prints fresh frames per second and the
// median build, gather, sRGB conversion and JPEG times, and the ratio.
//   build/bench/viewer_bench [SCENE_DIR] [SECONDS_PER_RUN=3] [UPSCALE=1] [ROUNDS=2]
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "app/cli_options.h"
#include "app/messages.h"
#include "app/viewer/view_session.h"
#include "core/timer.h"

namespace {

using namespace lgtsim;

struct RunFigures {
  double fps = 0;
  int fresh = 0, stale = 0;
  double build = 0, gather = 0, convert = 0, jpeg = 0, frame = 0;
};

double Median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

RunFigures RunLoop(const std::shared_ptr<const RgbdScene>& scene, bool pipelined, double seconds) {
  viewer::ViewParameters params(scene, {{"method", "tree"}, {"pupil", "4"}});
  std::mutex m;
  std::vector<double> build, gather, convert, jpeg, frame;
  uint64_t last_seq = 0;
  RunFigures out;
  viewer::FrameLoop* self = nullptr;
  viewer::FrameLoop loop(
      [&](viewer::Frame f) {
        {
          std::lock_guard lock(m);
          (f.seq > last_seq ? out.fresh : out.stale)++;
          last_seq = f.seq;
          build.push_back(f.info["build_ms"]);
          gather.push_back(f.info["gather_ms"]);
          convert.push_back(f.info["convert_ms"]);
          jpeg.push_back(f.info["jpeg_ms"]);
          frame.push_back(f.info["frame_ms"]);
        }
        self->Delivered();
      },
      [](const std::string& e) { std::fprintf(stderr, "frame failed: %s\n", e.c_str()); }, 95,
      pipelined ? 3 : 2, pipelined);
  self = &loop;
  loop.Submit(params.Apply(R"({"set": {"sphere": 0.5}})"));  // warm: the first frame builds the stack
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  {
    std::lock_guard lock(m);
    out.fresh = out.stale = 0;
    build.clear(), gather.clear(), convert.clear(), jpeg.clear(), frame.clear();
  }
  const auto start = std::chrono::steady_clock::now();
  for (int k = 1; MsSince(start) < seconds * 1000; ++k) {
    loop.Submit(params.Apply(R"({"set": {"sphere": )" + std::to_string(0.5 + (k % 300) / 100.0) + "}}"));
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  std::lock_guard lock(m);
  out.fps = out.fresh / (MsSince(start) / 1000);
  out.build = Median(build), out.gather = Median(gather), out.convert = Median(convert);
  out.jpeg = Median(jpeg), out.frame = Median(frame);
  return out;
}

std::string LoadAverage() {
  std::ifstream in("/proc/loadavg");
  std::string a, b, c;
  in >> a >> b >> c;
  return a + " " + b + " " + c;
}

}  // namespace

int main(int argc, char** argv) {
  cli::SetQuiet(true);
  cli::SetWarningsOnStderr(false);
  cli::SceneArgs args;
  args.scene_dir = argc > 1 && argv[1][0] != 0 ? argv[1] : LGTSIM_SCENE_DIR;
  const double seconds = argc > 2 ? std::stod(argv[2]) : 3;
  args.upscale = argc > 3 ? std::stoi(argv[3]) : 1;
  const int rounds = argc > 4 ? std::stoi(argv[4]) : 2;
  const auto scene = std::make_shared<const RgbdScene>(cli::LoadScene(args));
  std::printf("viewer frame loop, %dx%d, tree gather, JPEG q95 4:4:4, %u hardware threads; load %s\n",
              scene->width(), scene->height(), std::thread::hardware_concurrency(), LoadAverage().c_str());
  double fps[2] = {0, 0};
  for (int round = 0; round < rounds; ++round) {
    for (const bool pipelined : {false, true}) {
      const RunFigures r = RunLoop(scene, pipelined, seconds);
      fps[pipelined] += r.fps / rounds;
      std::printf(
          "  %-9s %5.1f fresh fps (%d fresh, %d stale); median ms: frame %.1f = build %.2f + gather %.1f + "
          "sRGB %.1f + JPEG %.1f (+ waits); load %s\n",
          pipelined ? "pipelined" : "serial", r.fps, r.fresh, r.stale, r.frame, r.build, r.gather, r.convert,
          r.jpeg, LoadAverage().c_str());
    }
  }
  std::printf("mean over %d rounds: serial %.1f fps, pipelined %.1f fps, ratio %.2f\n", rounds, fps[0],
              fps[1], fps[0] > 0 ? fps[1] / fps[0] : 0);
  return 0;
}
