// lgtsim animate: a video of a path through eye parameters (an accommodation
// sweep, a focus pull, a pupil change, or keyframes), each frame the `render`
// of its own eye flags (app/animation.h), rendered with one held plane stack
// and pyramid (view/held_renderer.h) and written as MP4, GIF
// or PNG frames (app/video_output.h).
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <future>
#include <memory>

#include "app/animation.h"
#include "app/cli_options.h"
#include "app/commands.h"
#include "app/lca_render.h"
#include "app/messages.h"
#include "app/provenance.h"
#include "app/render_job.h"
#include "app/video_output.h"
#include "core/error.h"
#include "core/eye.h"
#include "core/text_io.h"
#include "core/timer.h"

namespace lgtsim::cli {

namespace {

// OUT.json beside an output (a folder's beside the folder).
std::string SidecarOf(std::string path) {
  while (path.size() > 1 && path.back() == '/') path.pop_back();
  return SidecarPath(path);
}

// Silences Info while it lives (per-frame lines), restoring the setting after.
struct QuietScope {
  bool was = Quiet();
  QuietScope() { SetQuiet(true); }
  ~QuietScope() { SetQuiet(was); }
};

// Waits for the writes in flight; rethrows the first one's error.
void FinishWriting(std::vector<std::future<void>>& writing) {
  for (std::future<void>& w : writing) w.get();
  writing.clear();
}

struct FrameEye {
  EyeFlags flags;
  Eye eye;
  EyeNotes notes;
};

struct AnimateCommand {
  SceneArgs scene;
  EyeArgs eye;
  RenderArgs model;
  bool lca = false, diffraction = false, sweep = false, no_sidecar = false, progress = false;
  std::string focus_pull, pupil_change, keyframes;
  int frames = 48, threads = 0, quality = kDefaultVideoQuality;
  double fps = 24;
  std::vector<std::string> outputs;

  // The eye flags given on the command line, as given.
  static EyeFlags BaseFlags(const CLI::App& sub) {
    EyeFlags base;
    for (const CLI::Option* o : sub.get_options())
      // Not the flags (--lca, --diffraction): they hold for the whole animation, not per frame.
      if (o->get_group() == "Eye" && o->count() > 0 && o->get_expected_max() != 0)
        base.emplace_back(o->get_name(), o->results().back());
    return base;
  }

  void CheckOutputs() const {
    std::vector<std::pair<std::string, std::string>> out;
    for (const std::string& path : outputs) {
      RequireWritableVideoPath(path);
      out.push_back({"--output", path});
      if (!no_sidecar) out.push_back({"the sidecar of --output", SidecarOf(path)});
    }
    RequireDistinctFiles(out, {{"--scene", scene.scene_dir},
                               {"--color", scene.color_path},
                               {"--depth", scene.depth_path},
                               {"--calib", scene.calib_path},
                               {"--zernike", eye.zernike},
                               {"--keyframes", keyframes}});
  }

  // The frames' eye flags for the chosen path.
  std::vector<EyeFlags> PathFrames(const CLI::App& sub, const RgbdScene& s) const {
    const EyeFlags base = BaseFlags(sub);
    const bool focus_given = eye.focus_m || eye.accommodation_D;
    if (sweep) {
      Require(!focus_given,
              "--accommodation-sweep sets the accommodation of every frame: leave out --focus and "
              "--accommodation");
      Require(eye.amplitude_D || eye.age,
              "--accommodation-sweep runs from 0 D to the eye's amplitude: give "
              "--amplitude D or --age YEARS");
      return AccommodationSweep(base, eye.amplitude_D ? *eye.amplitude_D : HofstetterAmplitude(*eye.age),
                                frames);
    }
    if (!focus_pull.empty()) {
      Require(!focus_given,
              "--focus-pull sets the focus of every frame: leave out --focus and --accommodation");
      const auto [a, b] = ParsePixelPair(focus_pull, s.color.size(), "--focus-pull");
      const double da = s.depth_m.at<float>(a), db = s.depth_m.at<float>(b);
      Info("lgtsim: focus pull from %.3f m (pixel %d,%d) to %.3f m (pixel %d,%d)\n", da, a.x, a.y, db, b.x,
           b.y);
      return FocusPull(base, da, db, frames);
    }
    if (!pupil_change.empty()) {
      Require(sub.get_option("--pupil")->count() == 0,
              "--pupil-change sets the pupil of every frame: leave out --pupil");
      const auto [from, to] = ParseNumberPair(pupil_change, "--pupil-change");
      for (double mm : {from, to})
        Require(mm >= kMinPupilMm && mm <= kMaxPupilMm, "--pupil-change: " + ShortestText(mm) +
                                                            " mm is outside " + ShortestText(kMinPupilMm) +
                                                            ".." + ShortestText(kMaxPupilMm) + " mm");
      return PupilChange(base, from, to, frames);
    }
    Require(sub.get_option("--frames")->count() == 0,
            "--keyframes gives each segment's frames (\"frames\" or \"seconds\"): leave out --frames");
    return AsInputError([&] { return KeyframePath(base, ReadJsonFile(keyframes), fps, keyframes); });
  }

  // Every frame's eye, resolved before any render: a bad frame fails at once.
  static std::vector<FrameEye> ResolveFrames(const std::vector<EyeFlags>& path) {
    std::vector<FrameEye> out(path.size());
    const QuietScope quiet;  // MakeEye's per-frame lines; warnings still print
    for (size_t k = 0; k < path.size(); ++k) {
      out[k].flags = path[k];
      out[k].eye = MakeEye(ParseEyeFlags(path[k], "frame " + std::to_string(k)), &out[k].notes);
    }
    return out;
  }

  void Run(const CLI::App& sub) const {
    const int paths = sweep + !focus_pull.empty() + !pupil_change.empty() + !keyframes.empty();
    Require(paths == 1,
            "give one path: --accommodation-sweep, --focus-pull X1,Y1:X2,Y2, --pupil-change FROM:TO or "
            "--keyframes FILE");
    CheckOutputs();
    const ThreadLimit limit(threads);
    const auto load_start = std::chrono::steady_clock::now();
    RgbdScene s = LoadScene(scene);
    const double load_ms = MsSince(load_start);
    const std::vector<FrameEye> frame_eyes = ResolveFrames(PathFrames(sub, s));
    const int n = static_cast<int>(frame_eyes.size());
    // A frame counter rewritten in place on a terminal; a line per frame in a
    // log only when --progress asks for it.
    const bool on_terminal = !Quiet() && ::isatty(STDERR_FILENO) == 1;
    HeldRenderer held(std::move(s));
    const RenderExtras extras = {
        lca, diffraction, model.border == "crop", {model.max_seconds, model.max_memory_gb}};
    std::vector<std::unique_ptr<FrameWriter>> writers;
    nlohmann::json frames_json = nlohmann::json::array();
    double build_ms = 0, gather_ms = 0, encode_ms = 0;
    std::vector<double> output_ms;           // encode time of each output
    std::vector<std::future<void>> writing;  // after `writers`: its futures wait before the writers go
    const auto start = std::chrono::steady_clock::now();
    cv::Size size;
    for (int k = 0; k < n; ++k) {
      const FrameEye& f = frame_eyes[k];
      cv::Mat image;
      {
        const QuietScope quiet;  // --planes/--rays auto would print their choice per frame
        const RenderSettings settings = MakeRenderSettings(model, *held.SceneFor(f.notes.worn_lens), &f.eye);
        image = held.Render(f.eye, f.notes.worn_lens, settings, extras);
      }
      build_ms += held.last().build_ms;
      gather_ms += held.last().gather_ms;
      if (k == 0) {
        size = image.size();
        for (const std::string& path : outputs) writers.push_back(OpenFrameWriter(path, size, fps, quality));
        output_ms.assign(writers.size(), 0);
      }
      Require(image.size() == size, "frame " + std::to_string(k) + " is " + std::to_string(image.cols) + "x" +
                                        std::to_string(image.rows) + ", frame 0 " +
                                        std::to_string(size.width) + "x" + std::to_string(size.height) +
                                        ": --border crop keeps each eye's own interior; use clamp or mirror");
      // Frame k is encoded, each output on its own thread, while frame k+1
      // renders (a GIF frame alone takes longer than a gather).
      FinishWriting(writing);  // frame k-1's writes are done (or throw here)
      for (size_t i = 0; i < writers.size(); ++i)
        writing.push_back(std::async(std::launch::async, [&writers, &output_ms, i, image] {
          const auto encode_start = std::chrono::steady_clock::now();
          writers[i]->Add(image);
          output_ms[i] += MsSince(encode_start);
        }));
      frames_json.push_back({{"eye_flags", FlagList(f.flags)},
                             {"accommodation_D", f.eye.accommodation_D},
                             {"pupil_mm", f.eye.pupil_mm}});
      if (on_terminal) std::fprintf(stderr, "\ranimate: frame %d/%d", k + 1, n);
      if (progress && !Quiet() && !on_terminal) std::fprintf(stderr, "animate: frame %d/%d\n", k + 1, n);
    }
    FinishWriting(writing);
    if (on_terminal) std::fprintf(stderr, "\n");
    const double total_ms = MsSince(start);
    for (double ms : output_ms) encode_ms += ms;
    nlohmann::json fields = CommandJson(sub, "animate", {"--output"});
    fields["frames"] = frames_json;
    fields["fps"] = fps;
    fields["scene"] = {{"width", held.scene().width()},
                       {"height", held.scene().height()},
                       {"focal_px", held.scene().focal_px}};
    fields["inputs"] = InputsJson({{"--scene", scene.scene_dir},
                                   {"--color", scene.color_path},
                                   {"--depth", scene.depth_path},
                                   {"--calib", scene.calib_path},
                                   {"--zernike", eye.zernike},
                                   {"--keyframes", keyframes}});
    fields["timings_ms"] = {{"scene_load", load_ms},
                            {"frames", total_ms},
                            {"build", build_ms},
                            {"gather", gather_ms},
                            {"encode", encode_ms}};
    std::vector<PendingFile> sidecars;
    for (size_t i = 0; i < outputs.size(); ++i) {
      fields["format"] = writers[i]->Format();
      fields["timings_ms"]["encode_this_output"] = output_ms[i];
      if (!no_sidecar) {
        nlohmann::json side = Sidecar(fields);
        AddRelativePaths(side, SidecarOf(outputs[i]));
        sidecars.push_back(WriteTextPending(SidecarOf(outputs[i]), side.dump(2) + "\n"));
      }
    }
    for (auto& w : writers) w->Commit();
    for (PendingFile& p : sidecars) p.Commit();  // last: a sidecar means its video is complete
    Info(
        "lgtsim: %d frames %dx%d at %g fps: build %.1f ms, gather %.1f ms, encode %.1f ms in all (%.1f ms a "
        "frame) -> ",
        n, size.width, size.height, fps, build_ms, gather_ms, encode_ms, total_ms / n);
    for (size_t i = 0; i < outputs.size(); ++i)
      Info("%s%s (%s, %.1f ms a frame)", i ? ", " : "", outputs[i].c_str(), writers[i]->Format().c_str(),
           output_ms[i] / n);
    Info("\n");
  }
};

}  // namespace

void AddAnimateCommand(CLI::App& app) {
  auto cmd = std::make_shared<AnimateCommand>();
  CLI::App* sub = app.add_subcommand(
      "animate",
      "Write a video of a path through eye parameters, each frame the `render` of its own eye (the same "
      "scene, eye "
      "and model options as render): an accommodation sweep, a focus pull between two pixels, a pupil "
      "change, or "
      "keyframes from JSON (docs/animate.md). Writes .mp4 (H.264, else MPEG-4), .gif, or a folder of PNG "
      "frames "
      "(a name ending in '/'), each with OUT.json beside it listing every frame's eye flags.");
  AddRenderedViewOptions(sub, cmd->scene, cmd->eye, cmd->model, cmd->lca, cmd->diffraction);
  sub->add_flag("--accommodation-sweep", cmd->sweep,
                "accommodation from 0 D (relaxed: focused far) to the amplitude (--amplitude or --age): "
                "focused nearest")
      ->group("Path");
  sub->add_option(
         "--focus-pull", cmd->focus_pull,
         "X1,Y1:X2,Y2: focus from the depth at the first pixel to the depth at the second (even steps in "
         "diopters), each frame accommodating as --focus does, within the amplitude")
      ->group("Path");
  sub->add_option("--pupil-change", cmd->pupil_change, "FROM:TO: the pupil diameter in mm, in even steps")
      ->group("Path");
  sub->add_option(
         "--keyframes", cmd->keyframes,
         "a JSON file of keyframes: eye flags by name, each later keyframe with \"frames\" or \"seconds\" "
         "from the one before, numbers interpolated linearly (docs/animate.md)")
      ->group("Path");
  sub->add_option("--frames", cmd->frames, "frames of the sweep, pull or pupil change")
      ->check(WholeInRange(1, kMaxFrames))
      ->capture_default_str()
      ->group("Path");
  sub->add_option("--fps", cmd->fps,
                  "frames per second of the video (a GIF stores whole centiseconds per frame)")
      ->check(InRange(1, 100, "fps"))
      ->capture_default_str()
      ->group("Output");
  sub->add_option("--quality", cmd->quality,
                  "MP4 quality, 1..100 (higher: closer to the frames, larger files): x264's CRF = 51 (100 - "
                  "Q) / 100, so 55 is x264's default CRF 23 and 100 its CRF 0; GIF and PNG frames have none")
      ->check(WholeInRange(1, 100))
      ->capture_default_str()
      ->group("Output");
  sub->add_option(
         "-o,--output", cmd->outputs,
         "output: .mp4, .gif, or a folder of PNG frames (ending in '/'; it must not hold files); several "
         "outputs take the same frames")
      ->required()
      ->group("Output");
  sub->add_flag("--no-sidecar", cmd->no_sidecar, "write no OUT.json beside each output")->group("Output");
  sub->add_flag("--progress", cmd->progress,
                "a line per frame on stderr when it is not a terminal (on a terminal a counter shows anyway)")
      ->group("Output");
  AddThreadsOption(sub, cmd->threads);
  sub->callback([cmd, sub] { cmd->Run(*sub); });
}

}  // namespace lgtsim::cli
