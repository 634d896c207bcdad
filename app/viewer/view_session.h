// What `lgtsim view` does with a scene, without the network: the viewer's
// parameters and their messages (ViewParameters, ViewState), the frame of a
// state (FrameRenderer, then FrameEncoder: its JPEG and the PSF at the focus
// distance) and the loop that always renders the newest state, encoding one
// frame while it renders the next (FrameLoop).
//
// Parameters are the CLI's flags. A message's keys are the fields of
// view/parameters.h ("sphere" is --sphere, "gather" --gather) and the
// switches "lca" and "diffraction"; each value is checked by its field as the
// CLI checks its flag, the set resolved by MakeEye / MakeRenderSettings, and a
// frame is rendered by the held renderer `lgtsim render` uses
// (view/held_renderer.h), so every range, default and message is the CLI's
// and a viewer frame is `lgtsim render` with those flags, bit for bit.
// A message is applied all or nothing: any fault throws lgtsim::Error naming
// it, and the state in force stays as it was.
#pragma once
#include <tbb/task_group.h>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "app/cli_options.h"
#include "lgt/render.h"
#include "view/held_renderer.h"

namespace lgtsim::viewer {

// The flags a message may set, by message key ("vertex-mm" -> "--vertex-mm";
// "lca": true is --lca), and the ranges the page's controls use (the fields'
// checks, view/parameters.h).
const std::map<std::string, std::string>& MessageKeys();
nlohmann::json ControlRanges();

// One accepted parameter set, resolved: immutable once made, shared between
// the network thread and the render thread.
struct ViewState {
  uint64_t seq = 0;                           // 1, 2, ... in the order accepted
  std::map<std::string, std::string> values;  // message key -> flag text
  Eye eye;
  cli::EyeNotes notes;
  RenderSettings settings;
  RenderExtras extras;                        // --lca, --diffraction; the frame's budget
  std::shared_ptr<const RgbdScene> scene;     // as loaded (the renderer sees it through notes.worn_lens)
  std::shared_ptr<const cv::Mat> distance_m;  // CV_32FC1 object distance (m) behind each displayed pixel
  std::optional<cv::Point> focus_pixel;       // the pixel clicked to focus, while "focus" is its depth
};

// The state's facts for the page: parameters, the eye as resolved, the focus
// (distance, accommodation, residual defocus), warnings.
nlohmann::json StateJson(const ViewState& s);

class ViewParameters {
 public:
  // `scene` is the input as loaded; `initial` the starting values (keys of
  // MessageKeys). Throws when they do not resolve.
  ViewParameters(std::shared_ptr<const RgbdScene> scene, std::map<std::string, std::string> initial);

  // A message from the page, JSON text: {"set": {KEY: number|string|null}}
  // (null: back to the CLI's default) or {"focus_at": [COLUMN, ROW]}
  // (accommodate to that displayed pixel's depth). Returns the new state and
  // makes it current; throws lgtsim::Error naming the fault and changes nothing.
  std::shared_ptr<const ViewState> Apply(const std::string& message);
  std::shared_ptr<const ViewState> current() const { return current_; }
  // What "zernike" may name: the presets, and the file `lgtsim view --zernike`
  // gave (a message names no other file).
  const std::vector<std::string>& zernike_choices() const { return zernike_choices_; }

 private:
  std::shared_ptr<const ViewState> Resolve(std::map<std::string, std::string> values,
                                           std::optional<cv::Point> focus_pixel) const;
  std::shared_ptr<const RgbdScene> input_;
  std::shared_ptr<const cv::Mat> input_distance_;
  std::shared_ptr<const ViewState> current_;
  std::vector<std::string> zernike_choices_;
  float nearest_m_ = 0;  // the input's nearest depth: a worn lens must lie before it
  uint64_t next_seq_ = 1;
};

// One frame: the JPEG of the render and its timings, and the PSF (PNG, peak
// = white) at the focus distance when one is set.
struct Frame {
  uint64_t seq = 0;
  std::string jpeg;
  nlohmann::json info;  // {"type": "frame", "seq", "width", "height", "gather", "build_ms", "gather_ms",
                        // "convert_ms", "jpeg_ms", "encode_ms", "frame_ms", "bytes"}
  std::string psf_png;  // empty: unchanged since the last frame, or no focus distance
  nlohmann::json psf_info;
};

// A state rendered and not yet encoded: the hand-over between the two stages.
struct RenderedFrame {
  std::shared_ptr<const ViewState> state;
  cv::Mat image;  // CV_32FC3 linear, owned (the next render writes a new one)
  double build_ms = 0, gather_ms = 0;
  std::chrono::steady_clock::time_point start;  // when its render began
  bool cancelled = false;                       // FrameRenderer::Cancel ended it early: `image` is not whole
};

// The render stage: view/held_renderer.h's HeldRenderer over the state's scene
// (its plane stack rebuilt when the worn lens changes, its rays when the eye
// changes), run in a TBB context of its own so that Cancel stops it.
class FrameRenderer {
 public:
  RenderedFrame Render(std::shared_ptr<const ViewState> s);
  // Ends the render in progress, and every later one, early: their parallel
  // loops (TBB tasks bound to this renderer's context) skip the rows not yet
  // begun, and the frame comes back cancelled. For a loop that is stopping:
  // there is no undoing it. Any thread may call it.
  void Cancel() { context_.cancel_group_execution(); }

 private:
  tbb::task_group_context context_;
  std::optional<HeldRenderer> held_;  // over the scene of the last state rendered
};

// The encode stage: the JPEG of a rendered frame, and the PSF at the focus
// distance when it changed since the last frame this encoder made.
class FrameEncoder {
 public:
  explicit FrameEncoder(int jpeg_quality = 95);
  Frame Encode(const RenderedFrame& r);

 private:
  int quality_;
  std::optional<std::pair<Eye, double>> psf_key_;  // eye and diopters of the last PSF sent
  std::string psf_model_;
};

// Both stages in one call, on one thread.
class FrameMaker {
 public:
  explicit FrameMaker(int jpeg_quality = 95) : encoder_(jpeg_quality) {}
  Frame Make(const ViewState& s);

 private:
  FrameRenderer renderer_;
  FrameEncoder encoder_;
};

// The 8-bit sRGB JPEG (4:4:4) of a linear CV_32FC3 RGB image (core/image.h's EncodeEightBit).
std::string EncodeJpeg(const cv::Mat& linear_rgb, int quality);

// The render loop. Submit() replaces the waiting state (states that arrive
// faster than frames overwrite one another: the newest wins). Pipelined (the
// default), a render thread renders the newest state and hands the image to
// an encode thread, which encodes it while the next state renders, and hands
// the frame to `deliver` (called on the encode thread); not pipelined, one
// thread does both in turn. At most `max_in_flight` frames are begun and not
// yet acknowledged (Delivered()), so a slow reader does not queue frames
// without bound. A stage that throws hands its message to `fail`.
// RequestStop() returns at once: no frame is begun or delivered after it, and
// the render in progress is cancelled (its remaining rows are skipped, so a
// closed socket's slow frame stops taking CPU from the others). The
// destructor waits for what is left of that frame (FrameLoopReaper destroys
// loops off the caller's thread).
class FrameLoop {
 public:
  FrameLoop(std::function<void(Frame)> deliver, std::function<void(const std::string&)> fail,
            int jpeg_quality = 95, int max_in_flight = 3, bool pipelined = true);
  ~FrameLoop();
  FrameLoop(const FrameLoop&) = delete;
  FrameLoop& operator=(const FrameLoop&) = delete;

  void Submit(std::shared_ptr<const ViewState> state);
  void Delivered();
  void RequestStop();
  int frames_made() const;

 private:
  void RenderStage();
  void EncodeStage();
  bool HandOver(RenderedFrame r);  // to the encode stage; false when stopped
  void Finish(const RenderedFrame& r);
  void Failed(const std::string& message);
  std::function<void(Frame)> deliver_;
  std::function<void(const std::string&)> fail_;
  FrameRenderer renderer_;
  FrameEncoder encoder_;
  const int max_in_flight_;
  mutable std::mutex mutex_;
  std::condition_variable wake_;
  std::shared_ptr<const ViewState> waiting_;
  std::optional<RenderedFrame> rendered_;  // waiting for the encode stage
  int in_flight_ = 0, made_ = 0;
  bool stop_ = false;
  std::thread render_thread_, encode_thread_;
};

// Destroys retired FrameLoops on a thread of its own, so that whoever retires
// one (the server's network thread, when a socket closes mid-frame) never
// waits for a render. The destructor (or Drain) waits for every retired loop.
class FrameLoopReaper {
 public:
  FrameLoopReaper();
  ~FrameLoopReaper();
  FrameLoopReaper(const FrameLoopReaper&) = delete;
  FrameLoopReaper& operator=(const FrameLoopReaper&) = delete;

  // Stops `loop` (RequestStop) and hands it over; returns at once.
  void Retire(std::unique_ptr<FrameLoop> loop);
  // Returns once every loop retired so far is destroyed.
  void Drain();

 private:
  void Run();
  std::mutex mutex_;
  std::condition_variable wake_, drained_;
  std::vector<std::unique_ptr<FrameLoop>> queue_;
  bool busy_ = false, stop_ = false;
  std::thread thread_;
};

}  // namespace lgtsim::viewer
