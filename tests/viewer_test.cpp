// The viewer without the network (app/viewer/view_session.h): messages are
// the CLI's flags and are applied all or nothing, a frame is `render`'s image,
// the render loop coalesces, and memory stays flat over 10,000 frames. Then
// the server over the loopback (view_server.h): only the token, the bound
// Host and the page's Origin are let in, --max-clients is a cap, and memory
// stays flat over 200 connections. The browser test
// (tests/viewer/test_viewer.py) drives the same code through a real page.
#include <gtest/gtest.h>

#include <boost/asio/connect.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/read.hpp>
#include <boost/asio/write.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/websocket.hpp>

#include <sys/resource.h>
#include <unistd.h>
#include <algorithm>
#include <atomic>
#include <chrono>
#include <fstream>
#include <future>
#include <random>
#include <set>
#include <thread>

#include "app/messages.h"
#include "app/render_job.h"
#include "app/viewer/view_server.h"
#include "app/viewer/view_session.h"
#include "core/error.h"
#include "core/image.h"
#include "core/timer.h"
#include "lgt/render.h"
#include "test_util.h"

namespace lgtsim {
namespace {

using viewer::FrameLoop;
using viewer::FrameMaker;
using viewer::ViewParameters;
using viewer::ViewState;

// A small synthetic scene: noise colour, depth from 0.4 to 4 m in bands.
std::shared_ptr<const RgbdScene> SmallScene(int width = 96, int height = 64, double focal_px = 120) {
  cv::Mat colour(height, width, CV_32FC3), depth(height, width, CV_32FC1);
  cv::RNG rng(7);
  rng.fill(colour, cv::RNG::UNIFORM, 0.0, 1.0);
  for (int r = 0; r < height; ++r)
    for (int c = 0; c < width; ++c) depth.at<float>(r, c) = 0.4f + 3.6f * static_cast<float>((c / 8) % 6) / 5;
  return std::make_shared<const RgbdScene>(MakeScene(colour, depth, focal_px));
}

long ResidentBytes() {
  std::ifstream statm("/proc/self/statm");
  long size = 0, resident = 0;
  statm >> size >> resident;
  return resident * sysconf(_SC_PAGESIZE);
}

class Viewer : public ::testing::Test {
 protected:
  void SetUp() override {
    cli::SetQuiet(true);
    cli::SetWarningsOnStderr(false);  // as `lgtsim view`: the warnings travel in the state
  }
  std::shared_ptr<const RgbdScene> scene = SmallScene();
};

TEST_F(Viewer, ValuesAreTheCliFlags) {
  ViewParameters p(scene, {{"gather", "tree"}});
  const auto s = p.Apply(R"({"set": {"sphere": 1.5, "cylinder": -0.5, "axis": 30, "pupil": "5"}})");
  EXPECT_EQ(s->seq, 1u);
  EXPECT_EQ(s->eye.refraction, (Refraction{1.5, -0.5, 30}));
  EXPECT_EQ(s->eye.pupil_mm, 5);
  EXPECT_EQ(s->settings.model, GatherModel::kTree);
  // The clinical form: the CLI's --rx, clinical sign and axis (180 - 20 = 160 on screen).
  const auto rx =
      p.Apply(R"({"set": {"rx": "-1.00 -0.50 x 20", "sphere": null, "cylinder": null, "axis": null}})");
  EXPECT_EQ(rx->eye.refraction, ParsePrescription("-1.00 -0.50 x 20"));
  EXPECT_DOUBLE_EQ(rx->eye.refraction.axis_deg, 160);
  EXPECT_EQ(rx->values.count("sphere"), 0u);
  const auto worn = p.Apply(R"({"set": {"wearing": "-1.00 -0.50 x 20", "vertex-mm": 12}})");
  ASSERT_TRUE(worn->notes.worn_lens.has_value());
  // The scene as loaded (the frame renderer sees it through the lens, off the
  // network thread); the depth behind each displayed pixel moves with the lens.
  EXPECT_EQ(worn->scene, rx->scene);
  EXPECT_NE(worn->distance_m, rx->distance_m);
  // A fully corrected eye at 12 mm is left with (almost) nothing: the effective power at the eye.
  EXPECT_NEAR(worn->eye.refraction.sphere_D, 0, 0.02);
}

TEST_F(Viewer, RefusedMessagesChangeNothing) {
  ViewParameters p(scene, {{"gather", "tree"}});
  const auto before = p.Apply(R"({"set": {"sphere": 2, "age": 40}})");
  const std::vector<std::pair<std::string, std::string>> bad = {
      {"{", "not JSON"},
      {"[1, 2]", "one object"},
      {R"({"set": {"sphere": 1}, "focus_at": [1, 1]})", "one object"},
      {R"({"hello": 1})", "unknown message 'hello'"},
      {R"({"set": {"spehre": 1}})", "unknown key 'spehre'"},
      {R"({"set": {"sphere": 99}})", "99 is outside -30..30 D"},
      {R"({"set": {"sphere": "abc"}})", "'abc' is not a number"},
      {R"({"set": {"sphere": true}})", "sphere: expected a number, a string or null"},
      {R"({"set": {"sphere": [1]}})", "sphere: expected a number"},
      {R"({"set": {"pupil": 0.1}})", "0.1 is outside 0.5..12 mm"},
      {R"({"set": {"sphere": 3, "gather": "magic"}})",
       "magic"},  // a good key beside a bad one: neither applies
      {R"({"set": {"rx": "-1.00"}})", "give --rx or --sphere"},
      {R"({"set": {"rx": "--sphere=3"}})", "--rx"},
      {R"({"set": {"planes": "auto"}})", "counts"},
      {R"({"set": {"wearing": "nonsense"}})", "nonsense"},
      {R"({"focus_at": [96, 0]})", "outside the 96x64 image"},
      {R"({"focus_at": [1.5, 2]})", "two whole numbers"},
      {R"({"focus_at": "centre"})", "two whole numbers"},
      {R"({"set": {"age": 40, "amplitude": 3}})", "--amplitude or --age"},
      {R"({"set": {"sphere": 1e400}})", "not JSON"},  // the parser refuses a number beyond double
  };
  for (const auto& [message, needle] : bad) {
    try {
      p.Apply(message);
      ADD_FAILURE() << "accepted " << message;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << message << " -> " << e.what();
    }
    EXPECT_EQ(p.current(), before) << message;  // the very state object: nothing half-applied
  }
  EXPECT_EQ(p.current()->values.at("sphere"), "2");
  EXPECT_EQ(p.Apply(R"({"set": {"sphere": 1}})")->seq, before->seq + 1);  // refusals took no number
}

// JSON integers are what they are: 2^64 - 1 is not -1 D (it was, read as
// long long); a subnormal vertex distance is refused, and every message
// after it still works (std::stod threw on it in every later message).
TEST_F(Viewer, IntegersAndSubnormalsAreReadAsWhatTheyAre) {
  ViewParameters p(scene, {{"gather", "tree"}});
  EXPECT_THROW(p.Apply(R"({"set": {"sphere": 18446744073709551615}})"), Error);
  EXPECT_EQ(p.current()->values.count("sphere"), 0u);
  EXPECT_THROW(p.Apply(R"({"set": {"sphere": -9223372036854775808}})"), Error);
  EXPECT_THROW(p.Apply(R"({"set": {"wearing": "1 0 x 0", "vertex-mm": 1e-320}})"), Error);
  // As text, CLI11 takes it (it is in 0..100 mm); what reads it back must too.
  p.Apply(R"({"set": {"wearing": "1 0 x 0", "vertex-mm": "1e-320"}})");
  const auto s = p.Apply(R"({"set": {"sphere": 1}})");
  EXPECT_EQ(s->values.at("sphere"), "1");
  EXPECT_THROW(p.Apply(R"({"set": {"wearing": "+83 0 x 0", "vertex-mm": 12}})"), Error);
  EXPECT_THROW(p.Apply(R"({"set": {"wearing": ""}})"), Error);
  EXPECT_EQ(p.Apply(R"({"set": {"axis": 10}})")->values.at("wearing"), "1 0 x 0");
}

TEST_F(Viewer, FocusAtAPixelAccommodatesToItsDepthWithinTheAmplitude) {
  ViewParameters p(scene, {{"gather", "tree"}});
  const float depth = scene->depth_m.at<float>(10, 20);
  const auto s = p.Apply(R"({"focus_at": [20, 10]})");
  ASSERT_TRUE(s->notes.focus.has_value());
  EXPECT_EQ(std::stod(s->values.at("focus")), depth);  // shortest round-trip text: the float exactly
  EXPECT_DOUBLE_EQ(s->notes.focus->target_D, 1.0 / depth);
  EXPECT_DOUBLE_EQ(s->eye.accommodation_D, 1.0 / depth);  // emmetrope, unlimited amplitude
  EXPECT_EQ(s->focus_pixel, cv::Point(20, 10));
  // Age 60: amplitude 0.5 D (Hofstetter) and a 0.4 m target (2.5 D): 2 D left over.
  const auto old = p.Apply(R"({"set": {"age": 60}})");
  const auto near = p.Apply(R"({"focus_at": [0, 0]})");
  ASSERT_FLOAT_EQ(scene->depth_m.at<float>(0, 0), 0.4f);
  EXPECT_NEAR(near->eye.accommodation_D, 0.5, 1e-12);
  EXPECT_NEAR(near->notes.focus->target_defocus_D, 1 / 0.4 - 0.5, 1e-6);  // float depth: 1e-6 D
  EXPECT_FALSE(near->notes.focus->reached());
  EXPECT_TRUE(viewer::StateJson(*near)["focus"]["pixel"] == nlohmann::json({0, 0}));
  (void)old;
  // Setting an accommodation by hand forgets the clicked pixel.
  EXPECT_FALSE(p.Apply(R"({"set": {"focus": null, "accommodation": 0.2}})")->focus_pixel.has_value());
}

TEST_F(Viewer, FrameIsRendersImageAsJpegAndThePsfFollowsTheFocus) {
  ViewParameters p(scene, {{"gather", "tree"}});
  FrameMaker maker(95);
  for (const char* message : {R"({"set": {"sphere": 2}})", R"({"set": {"gather": "footprint"}})",
                              R"({"set": {"wearing": "-1.50", "gather": "tree"}})"}) {
    const auto s = p.Apply(message);
    const viewer::Frame f = maker.Make(*s);
    const RenderResult one_shot = Render(cli::SceneForEye(*s->scene, s->notes), s->eye, s->settings);
    // The same image through the same deterministic encoder: the same bytes.
    EXPECT_EQ(f.jpeg, viewer::EncodeJpeg(one_shot.image, 95)) << message;
    EXPECT_EQ(f.info["seq"], s->seq);
    EXPECT_TRUE(f.psf_png.empty());  // no focus distance yet
  }
  const auto focused = p.Apply(R"({"focus_at": [50, 30]})");
  const viewer::Frame f = maker.Make(*focused);
  EXPECT_FALSE(f.psf_png.empty());
  EXPECT_NEAR(f.psf_info["distance_m"].get<double>(), scene->depth_m.at<float>(30, 50), 1e-6);
  EXPECT_TRUE(maker.Make(*focused).psf_png.empty() || focused->notes.worn_lens);  // unchanged: not resent
}

// The eye features beyond the gather, each as `lgtsim render` gives it: a
// frame's image equals the render's float output (.npy) bit for bit, and so
// its JPEG the JPEG of that output. The Motorcycle scene, the viewer's tree.
TEST_F(Viewer, FramesAreLgtsimRenderBitForBitWithLcaDiffractionAndZernike) {
  cli::SceneArgs args;
  args.scene_dir = testing::MotorcycleDir();
  const auto moto = std::make_shared<const RgbdScene>(cli::LoadScene(args));
  const std::filesystem::path dir = testing::TempDir("viewer_features");
  const std::string coefficients = (dir / "eye.zer").string();
  { std::ofstream(coefficients) << "pupil_mm 6\n7 0.6\n12 0.1\n"; }  // coma and spherical aberration
  // As `lgtsim view --zernike FILE`: the file and the presets are the choices.
  ViewParameters p(moto, {{"gather", "tree"}, {"zernike", coefficients}});
  EXPECT_EQ(p.zernike_choices(), (std::vector<std::string>{"young", "keratoconus", coefficients}));
  viewer::FrameRenderer renderer;
  viewer::FrameEncoder encoder(95);
  const std::vector<std::pair<std::string, std::string>> cases = {
      {R"({"set": {"pupil": 5}})", "--zernike " + coefficients + " --pupil 5"},
      {R"({"set": {"zernike": null, "lca": true, "sphere": 1.5}})", "--lca --sphere 1.5 --pupil 5"},
      {R"({"set": {"lca": false, "diffraction": true, "pupil": 2}})", "--diffraction --sphere 1.5 --pupil 2"},
      {R"({"set": {"diffraction": null, "zernike": "keratoconus", "pupil": 6}})",
       "--zernike keratoconus --sphere 1.5 --pupil 6"},
      {R"({"set": {"zernike": null, "lca": true, "diffraction": true, "wearing": "-1"}})",
       "--lca --diffraction --wearing -1 --sphere 1.5 --pupil 6"},
  };
  for (const auto& [message, flags] : cases) {
    const auto s = p.Apply(message);
    const viewer::RenderedFrame f = renderer.Render(s);
    ASSERT_FALSE(f.cancelled);
    const std::string out = (dir / "render.npy").string();
    ASSERT_EQ(testing::RunLgtsim("render --scene " + args.scene_dir + " --gather tree " + flags + " -o " +
                                 out + " --no-sidecar"),
              0)
        << flags;
    const cv::Mat cli = ReadNpy(out);
    ASSERT_EQ(cli.size(), f.image.size()) << flags;
    ASSERT_EQ(cli.type(), f.image.type()) << flags;
    EXPECT_EQ(cv::norm(cli, f.image, cv::NORM_INF), 0) << message << " vs render " << flags;
    EXPECT_EQ(encoder.Encode(f).jpeg, viewer::EncodeJpeg(cli, 95)) << message;
  }
  // A message names a preset or the command line's file, no other file.
  const auto before = p.current();
  for (const std::string other : {"/etc/passwd", "/dev/zero", "sharp"}) {
    try {
      p.Apply(R"({"set": {"zernike": ")" + other + R"("}})");
      ADD_FAILURE() << "accepted zernike " << other;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("is not one of young, keratoconus, " + coefficients),
                std::string::npos)
          << e.what();
    }
    EXPECT_EQ(p.current(), before);
  }
  for (const char* bad : {R"({"set": {"lca": 1}})", R"({"set": {"lca": "yes"}})"}) {
    EXPECT_THROW(p.Apply(bad), Error) << bad;
    EXPECT_EQ(p.current(), before);
  }
  EXPECT_EQ(p.Apply(R"({"set": {"zernike": ")" + coefficients + R"("}})")->values.at("zernike"),
            coefficients);
  std::filesystem::remove_all(dir);
}

TEST_F(Viewer, LoopRendersTheNewestStateAndCoalesces) {
  ViewParameters p(scene, {{"gather", "tree"}});
  std::mutex m;
  std::vector<uint64_t> seqs;
  FrameLoop* self = nullptr;
  FrameLoop loop(
      [&](viewer::Frame f) {
        std::this_thread::sleep_for(std::chrono::milliseconds(5));  // a slow reader
        std::lock_guard lock(m);
        seqs.push_back(f.seq);
        self->Delivered();
      },
      [](const std::string& e) { ADD_FAILURE() << e; }, 95, 1);
  self = &loop;
  uint64_t last = 0;
  for (int i = 0; i < 50; ++i) {
    const auto s = p.Apply(R"({"set": {"sphere": )" + std::to_string(0.1 * i) + "}}");
    last = s->seq;
    loop.Submit(s);
  }
  for (int i = 0; i < 2000; ++i) {
    {
      std::lock_guard lock(m);
      if (!seqs.empty() && seqs.back() == last) break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  std::lock_guard lock(m);
  ASSERT_FALSE(seqs.empty());
  EXPECT_EQ(seqs.back(), last);  // the newest parameters were rendered
  EXPECT_TRUE(std::is_sorted(seqs.begin(), seqs.end()));
  // 50 submissions in well under a millisecond against 5 ms per frame: a
  // handful of frames, not 50 (coalesced).
  EXPECT_LT(seqs.size(), 25u);
}

// The pipelined loop (the encode of one frame beside the render of the
// next) delivers, state by state, the frames the serial maker makes: the
// same JPEG bytes, the PSF where the focus changed.
TEST_F(Viewer, PipelinedFramesAreTheSerialFrames) {
  ViewParameters p(scene, {{"gather", "tree"}});
  std::mutex m;
  std::condition_variable cv;
  std::vector<viewer::Frame> frames;
  FrameLoop* self = nullptr;
  FrameLoop loop(
      [&](viewer::Frame f) {
        {
          std::lock_guard lock(m);
          frames.push_back(std::move(f));
        }
        cv.notify_all();
        self->Delivered();
      },
      [](const std::string& e) { ADD_FAILURE() << e; });
  self = &loop;
  FrameMaker maker;
  const std::vector<std::string> messages = {R"({"set": {"sphere": 1}})", R"({"focus_at": [50, 30]})",
                                             R"({"set": {"pupil": 6}})",
                                             R"({"set": {"gather": "footprint"}})"};
  for (size_t i = 0; i < messages.size(); ++i) {
    const auto s = p.Apply(messages[i]);
    loop.Submit(s);
    const viewer::Frame serial = maker.Make(*s);
    std::unique_lock lock(m);
    ASSERT_TRUE(cv.wait_for(lock, std::chrono::seconds(60), [&] { return frames.size() == i + 1; }));
    EXPECT_EQ(frames[i].seq, s->seq);
    EXPECT_EQ(frames[i].jpeg, serial.jpeg) << messages[i];
    EXPECT_EQ(frames[i].psf_png, serial.psf_png) << messages[i];
  }
}

// Retiring a loop returns while its frame is still being made: the server's
// network thread, which retires the loop of a socket closed mid-frame, never
// waits for a render. The frame here is held in `deliver` until released.
TEST_F(Viewer, RetiringALoopDoesNotWaitForItsFrame) {
  ViewParameters p(scene, {{"gather", "tree"}});
  std::mutex m;
  std::condition_variable cv;
  bool entered = false, release = false, left = false;
  auto loop = std::make_unique<FrameLoop>(
      [&](viewer::Frame) {
        std::unique_lock lock(m);
        entered = true;
        cv.notify_all();
        cv.wait(lock, [&] { return release; });
        left = true;
      },
      [](const std::string& e) { ADD_FAILURE() << e; });
  loop->Submit(p.current());
  {
    std::unique_lock lock(m);
    ASSERT_TRUE(cv.wait_for(lock, std::chrono::seconds(60), [&] { return entered; }));
  }
  viewer::FrameLoopReaper reaper;
  auto retired = std::async(std::launch::async, [&] { reaper.Retire(std::move(loop)); });
  // 10 s: Retire only locks a queue; a Retire that joined the loop would wait here until released.
  EXPECT_EQ(retired.wait_for(std::chrono::seconds(10)), std::future_status::ready);
  {
    std::lock_guard lock(m);
    EXPECT_FALSE(left);  // the frame is still in progress
    release = true;
  }
  cv.notify_all();
  retired.wait();
  reaper.Drain();  // the loop is gone once its frame ended
  std::lock_guard lock(m);
  EXPECT_TRUE(left);
}

// A cancelled renderer skips its render: the frame comes back marked, and a
// loop stopped in the middle of a slow frame (a closed socket's) ends it
// early rather than finishing it for no one. How early is printed, not
// asserted (the machine is shared); the browser test's first frame-rate part
// runs right after four such sockets close.
TEST_F(Viewer, StoppingALoopCancelsTheRenderInProgress) {
  ViewParameters p(scene, {{"gather", "tree"}});
  viewer::FrameRenderer whole, cancelled;
  EXPECT_FALSE(whole.Render(p.current()).cancelled);
  cancelled.Cancel();
  EXPECT_TRUE(cancelled.Render(p.current()).cancelled);

  ViewParameters slow(SmallScene(741, 500, 400),
                      {{"gather", "tree"}, {"rays", "20000"}, {"pupil", "8"}, {"sphere", "5"}});
  std::atomic<int> delivered = 0;
  auto loop = std::make_unique<FrameLoop>([&](viewer::Frame) { ++delivered; },
                                          [](const std::string& e) { ADD_FAILURE() << e; });
  loop->Submit(slow.current());
  std::this_thread::sleep_for(std::chrono::milliseconds(300));  // the frame is begun
  const auto t0 = std::chrono::steady_clock::now();
  viewer::FrameLoopReaper reaper;
  reaper.Retire(std::move(loop));
  reaper.Drain();
  const double drained_ms = MsSince(t0);
  const auto t1 = std::chrono::steady_clock::now();
  viewer::FrameRenderer().Render(slow.current());
  std::printf(
      "a 741x500 frame of 20,000 rays: %.0f ms whole; stopped 300 ms in, its loop ended %.0f ms later\n",
      MsSince(t1), drained_ms);
  EXPECT_EQ(delivered, 0);
}

// 1,000 random messages: random bytes, and JSON of valid and invalid keys
// with numbers, strings, nulls, arrays and objects. Each is applied or
// refused with lgtsim::Error; a refusal leaves the state in force; afterwards
// a frame still equals the one-shot render.
TEST_F(Viewer, ThousandRandomMessages) {
  ViewParameters p(scene, {{"gather", "tree"}});
  std::mt19937 rng(12345);
  std::vector<std::string> keys;
  for (const auto& [k, flag] : viewer::MessageKeys()) keys.push_back(k);
  keys.insert(keys.end(), {"zernike", "crop", "", "set", "__proto__"});
  auto value = [&]() -> nlohmann::json {
    switch (rng() % 8) {
      case 0: return std::uniform_real_distribution<double>(-40, 40)(rng);
      case 1: return static_cast<long long>(rng()) - (1LL << 31);
      case 2: return nullptr;
      case 3: return "x" + std::to_string(rng() % 100);
      case 4: return nlohmann::json::array({1, 2});
      case 5: return nlohmann::json::object({{"a", 1}});
      case 6: return std::uniform_real_distribution<double>(0.5, 8)(rng);
      default: return std::to_string(std::uniform_real_distribution<double>(-3, 3)(rng));
    }
  };
  int accepted = 0, refused = 0;
  for (int i = 0; i < 1000; ++i) {
    std::string message;
    if (i % 4 == 0) {
      message.resize(rng() % 64);
      for (char& c : message) c = static_cast<char>(rng() % 256);
    } else if (i % 4 == 1) {
      message = nlohmann::json(
                    {{"focus_at", {static_cast<int>(rng() % 200) - 50, static_cast<int>(rng() % 100) - 20}}})
                    .dump();
    } else {
      nlohmann::json set = nlohmann::json::object();
      for (int k = 0, n = 1 + rng() % 3; k < n; ++k) set[keys[rng() % keys.size()]] = value();
      message = nlohmann::json({{"set", set}}).dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
    }
    const auto before = p.current();
    try {
      const auto s = p.Apply(message);
      EXPECT_EQ(s, p.current());
      ++accepted;
    } catch (const Error&) {
      EXPECT_EQ(p.current(), before);
      ++refused;
    }
  }
  std::printf("1000 random messages: %d applied, %d refused\n", accepted, refused);
  EXPECT_GT(accepted, 50);  // the campaign reaches states beyond the first
  EXPECT_GT(refused, 500);
  const auto s = p.Apply(R"({"set": {"rx": null, "sphere": 1, "cylinder": 0, "axis": 0, "gather": "tree"}})");
  FrameMaker maker;
  EXPECT_EQ(maker.Make(*s).jpeg,
            viewer::EncodeJpeg(Render(cli::SceneForEye(*s->scene, s->notes), s->eye, s->settings).image, 95));
}

// 10,000 frames, each of a new eye (its tree rebuilt), through the loop
// and the frame maker: resident memory after frame 1,000 and after frame
// 10,000 differ by under 2 MiB. A leak of one JPEG of this scene (some
// 2 KiB) per frame would add 18 MiB; the tolerance catches any leak of
// 240 bytes a frame or more, and leaves room for the allocator's caches.
TEST_F(Viewer, MemoryStaysFlatOver10000Frames) {
  ViewParameters p(scene, {{"gather", "tree"}, {"rays", "37"}});
  std::mutex m;
  std::condition_variable cv;
  uint64_t delivered = 0;
  FrameLoop* self = nullptr;
  FrameLoop loop(
      [&](viewer::Frame f) {
        {
          std::lock_guard lock(m);
          delivered = f.seq;
        }
        cv.notify_all();
        self->Delivered();
      },
      [](const std::string& e) { ADD_FAILURE() << e; }, 95, 1);
  self = &loop;
  const auto start = std::chrono::steady_clock::now();
  long rss_at_1000 = 0;
  for (int i = 1; i <= 10000; ++i) {
    const std::string message = i % 100 == 0
                                    ? R"({"focus_at": [)" + std::to_string(i % 96) + ", 5]}"
                                    : R"({"set": {"sphere": )" + std::to_string((i % 400) * 0.01) + "}}";
    const auto s = p.Apply(message);
    loop.Submit(s);
    std::unique_lock lock(m);
    cv.wait(lock, [&] { return delivered == s->seq; });  // one frame per state: 10,000 frames
    if (i == 1000) rss_at_1000 = ResidentBytes();
  }
  const long growth = ResidentBytes() - rss_at_1000;
  std::printf("10000 frames in %.1f s (%d made); RSS %.1f MiB at frame 1000, growth %.3f MiB after\n",
              MsSince(start) / 1000, loop.frames_made(), rss_at_1000 / 1048576.0, growth / 1048576.0);
  EXPECT_EQ(loop.frames_made(), 10000);
  EXPECT_LT(growth, 2L << 20);
}

namespace net = boost::asio;
namespace beast = boost::beast;
namespace websocket = beast::websocket;
using tcp = net::ip::tcp;

// A server on a free loopback port, run on its own thread.
struct RunningServer {
  explicit RunningServer(std::shared_ptr<const RgbdScene> scene, int max_clients = 8) {
    viewer::ServerOptions o;
    o.port = 0;
    o.max_clients = max_clients;
    o.initial = {{"gather", "tree"}, {"rays", "37"}};
    server = std::make_unique<viewer::ViewServer>(scene, o);
    thread = std::thread([this] { server->Run(); });
  }
  ~RunningServer() {
    server->Stop();
    thread.join();
  }
  std::string host() const { return "127.0.0.1:" + std::to_string(server->port()); }
  std::unique_ptr<viewer::ViewServer> server;
  std::thread thread;
};

// One raw HTTP request; returns the reply's status code (0: closed unanswered).
int StatusOf(int port, const std::string& target, const std::string& host, const std::string& origin,
             bool upgrade) {
  net::io_context ioc;
  tcp::socket socket(ioc);
  socket.connect(tcp::endpoint(net::ip::make_address("127.0.0.1"), static_cast<unsigned short>(port)));
  std::string request = "GET " + target + " HTTP/1.1\r\nHost: " + host + "\r\n";
  if (!origin.empty()) request += "Origin: " + origin + "\r\n";
  if (upgrade)
    request +=
        "Upgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
        "Sec-WebSocket-Version: 13\r\n";
  request += "\r\n";
  net::write(socket, net::buffer(request));
  std::string reply(12, '\0');
  beast::error_code ec;
  const size_t n = net::read(socket, net::buffer(reply), ec);
  if (n < 12 || reply.compare(0, 5, "HTTP/") != 0) return 0;
  return std::stoi(reply.substr(9, 3));
}

// A WebSocket client of the page's URL; `status` is the upgrade's answer.
struct Client {
  Client(int port, const std::string& token) : ws(ioc) {
    net::connect(ws.next_layer(), std::vector{tcp::endpoint(net::ip::make_address("127.0.0.1"),
                                                            static_cast<unsigned short>(port))});
    const std::string host = "127.0.0.1:" + std::to_string(port);
    ws.set_option(websocket::stream_base::decorator(
        [host](websocket::request_type& r) { r.set(beast::http::field::origin, "http://" + host); }));
    websocket::response_type response;
    beast::error_code ec;
    ws.handshake(response, host, "/ws?token=" + token, ec);
    status = response.result_int();
  }
  std::string ReadText() {  // the next text message
    for (;;) {
      beast::flat_buffer b;
      ws.read(b);
      if (ws.got_text()) return beast::buffers_to_string(b.data());
    }
  }
  net::io_context ioc;
  websocket::stream<tcp::socket> ws;
  unsigned status = 0;
};

TEST_F(Viewer, OnlyTheTokenTheBoundHostAndThePagesOriginAreLetIn) {
  RunningServer s(scene);
  const int port = s.server->port();
  const std::string host = s.host(), page = "http://" + host, token = s.server->token();
  ASSERT_EQ(token.size(), 32u);
  EXPECT_EQ(s.server->url(), page + "/?token=" + token);
  const std::string ws = "/ws?token=" + token;
  EXPECT_EQ(StatusOf(port, ws, host, page, true), 101);
  EXPECT_EQ(StatusOf(port, ws, host, "", true), 101);  // a client that is not a browser
  EXPECT_EQ(StatusOf(port, "/?token=" + token, host, "", false), 200);
  EXPECT_EQ(StatusOf(port, ws, "localhost:" + std::to_string(port),
                     "http://localhost:" + std::to_string(port), true),
            101);
  // DNS rebinding: a page of evil.example, its name resolved to 127.0.0.1.
  const std::string evil = "evil.example:" + std::to_string(port);
  EXPECT_EQ(StatusOf(port, ws, evil, "http://" + evil, true), 403);
  EXPECT_EQ(StatusOf(port, "/?token=" + token, evil, "", false), 403);
  EXPECT_EQ(StatusOf(port, ws, host, "http://elsewhere.example", true), 403);  // another site's page
  EXPECT_EQ(StatusOf(port, ws, "127.0.0.1:1", page, true), 403);               // another port
  EXPECT_EQ(StatusOf(port, "/ws", host, page, true), 403);                     // no token
  EXPECT_EQ(StatusOf(port, "/", host, "", false), 403);
  EXPECT_EQ(StatusOf(port, "/ws?token=", host, page, true), 403);
  std::string wrong = token;
  wrong[31] = wrong[31] == '0' ? '1' : '0';
  EXPECT_EQ(StatusOf(port, "/ws?token=" + wrong, host, page, true), 403);
  EXPECT_EQ(StatusOf(port, "/ws?token=" + token + "0", host, page, true), 403);
  EXPECT_EQ(StatusOf(port, "/ws?x=1&token=" + token, host, page, true), 101);
  // Two servers, two tokens.
  RunningServer other(scene);
  EXPECT_NE(other.server->token(), token);
}

TEST_F(Viewer, MoreClientsThanTheCapAreRefused) {
  RunningServer s(scene, 2);
  const int port = s.server->port();
  const std::string token = s.server->token();
  auto a = std::make_unique<Client>(port, token);
  Client b(port, token);
  ASSERT_EQ(a->status, 101u);
  ASSERT_EQ(b.status, 101u);
  EXPECT_NE(a->ReadText().find("hello"), std::string::npos);
  const std::string host = s.host(), ws = "/ws?token=" + token;
  EXPECT_EQ(StatusOf(port, ws, host, "http://" + host, true), 503);
  a->ws.close(websocket::close_code::normal);
  a.reset();
  // The closed client's place is free once the server has let it go.
  int status = 0;
  for (int i = 0; i < 200 && status != 101; ++i) {
    status = StatusOf(port, ws, host, "http://" + host, true);
    if (status != 101) std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  EXPECT_EQ(status, 101);
}

// 200 pages opened (hello, input, state, first frame read) and closed:
// resident memory after the 200th within 10 % of after the first (the issue's
// bound), and within 10 % of after the 20th, when the allocator and TBB have
// their pools (a leak of a connection's frame loop, a thread and its stack,
// would add 8 MiB or more over the 180).
TEST_F(Viewer, MemoryStaysFlatOver200Connections) {
  RunningServer s(scene);
  long rss_at_1 = 0, rss_at_20 = 0;
  for (int i = 1; i <= 200; ++i) {
    Client c(s.server->port(), s.server->token());
    ASSERT_EQ(c.status, 101u);
    while (c.ReadText().find(R"("type":"frame")") == std::string::npos) {
    }
    c.ws.close(websocket::close_code::normal);
    if (i == 1) rss_at_1 = ResidentBytes();
    if (i == 20) rss_at_20 = ResidentBytes();
  }
  const long rss = ResidentBytes();
  std::printf("RSS %.1f MiB after the first connection, %.1f MiB after 20, %.1f MiB after 200\n",
              rss_at_1 / 1048576.0, rss_at_20 / 1048576.0, rss / 1048576.0);
  EXPECT_LT(std::abs(rss - rss_at_1), rss_at_1 / 10);
  EXPECT_LT(std::abs(rss - rss_at_20), rss_at_20 / 10);
}

// The CLI's flags and the viewer's message keys are made from one table
// (view/parameters.h; Python's keywords: tests/python/test_options.py): the
// same names, and a row added to the table is a flag at once.
TEST(OneTable, CliFlagsAndViewerKeysAreTheTablesFields) {
  std::set<std::string> table, view;
  for (const auto& f : EyeFields()) table.insert(f.name), view.insert(f.name);
  for (const auto& f : ModelFields()) table.insert(f.name), view.insert(f.name);
  for (const auto& f : BudgetFields()) table.insert(f.name);
  CLI::App app;
  cli::EyeArgs eye;
  cli::RenderArgs model;
  cli::AddEyeOptions(&app, eye);
  cli::AddRenderOptions(&app, model);
  cli::AddGatherOptions(&app, model);
  std::set<std::string> flags;
  for (const CLI::Option* o : app.get_options())
    if (!o->get_lnames().empty() && o->get_lnames()[0] != "help") flags.insert(o->get_lnames()[0]);
  EXPECT_EQ(flags, table);
  std::set<std::string> keys;
  for (const auto& [key, flag] : viewer::MessageKeys()) {
    keys.insert(key);
    EXPECT_EQ(flag, "--" + key);
  }
  // Beside the table, the switches --lca and --diffraction (app/lca_render.h;
  // Python's render(lca=, diffraction=)) are viewer keys too.
  view.insert("lca");
  view.insert("diffraction");
  EXPECT_EQ(keys, view);
  // `lgtsim render` has every field's flag, checked by the field.
  CLI::App render;
  cli::RenderJob job;
  cli::AddRenderJobOptions(&render, job);
  for (const std::string& name : table) EXPECT_NE(render.get_option_no_throw("--" + name), nullptr) << name;
  EXPECT_THROW(render.parse(std::vector<std::string>{"31", "--sphere"}), CLI::ValidationError);

  auto extended = EyeFields();
  extended.push_back({"test-only", "Eye", &EyeArgs::age, InRangeCheck(0, 1, "years"), "a row for this test"});
  CLI::App app2;
  cli::EyeArgs eye2;
  cli::AddFieldOptions(&app2, extended, eye2);
  app2.parse(std::vector<std::string>{"0.5", "--test-only"});
  EXPECT_EQ(eye2.age, 0.5);
  CLI::App app3;
  cli::AddFieldOptions(&app3, extended, eye2);
  EXPECT_THROW(app3.parse(std::vector<std::string>{"2", "--test-only"}), CLI::ValidationError);
}

// The CPU time this process has used (user + system), in seconds.
double CpuSeconds() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_utime.tv_sec + u.ru_stime.tv_sec + 1e-6 * (u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

// A page asks for a frame of seconds (741x500, the tree with 20,000 rays,
// pupil 8 mm, S = 5 D: some 4 s on the 2-core machine) and closes its socket
// 300 ms into it. The render stops within 1 s of the close: from 1 s after it,
// the process uses under 0.05 s of CPU in 0.5 s, and under a tenth of the
// rate it rendered at before the close (a render still running would use
// 0.5 to 1 s there on an idle 2-core machine, and on a shared one its rate
// before the close; the network thread and the client idle). The render must
// be seen running before the close (over 0.05 s of CPU in the 300 ms: 0.12
// to 0.6 s measured, the machine shared or not), or the test proves nothing.
// The moment the CPU falls quiet is printed (0.27 s measured).
TEST_F(Viewer, AHugeFrameStopsWithinASecondOfItsSocketClosing) {
  RunningServer s(SmallScene(741, 500, 400));
  Client c(s.server->port(), s.server->token());
  ASSERT_EQ(c.status, 101u);
  while (c.ReadText().find(R"("type":"frame")") == std::string::npos) {
  }
  c.ws.text(true);
  c.ws.write(net::buffer(std::string(R"({"set": {"rays": 20000, "pupil": 8, "sphere": 5}})")));
  for (std::string m = c.ReadText(); m.find(R"("type":"state")") == std::string::npos; m = c.ReadText())
    ASSERT_EQ(m.find(R"("type":"error")"), std::string::npos) << m;
  const double cpu_begun = CpuSeconds();
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  const double rendering_cpu = CpuSeconds() - cpu_begun;
  // What came meanwhile (a frame would come as text then binary) is unread:
  // the close below is the page's, mid-frame.
  const auto closed = std::chrono::steady_clock::now();
  beast::error_code ec;
  c.ws.next_layer().close(ec);  // the tab closed: no close handshake
  double quiet_at_s = -1, last_cpu = CpuSeconds();
  for (int k = 1; k <= 40 && quiet_at_s < 0; ++k) {  // 50 ms steps, for the printout
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    const double cpu = CpuSeconds();
    if (cpu - last_cpu < 0.005) quiet_at_s = MsSince(closed) / 1000 - 0.05;
    last_cpu = cpu;
  }
  std::this_thread::sleep_until(closed + std::chrono::milliseconds(1000));
  const double cpu_at_1s = CpuSeconds();
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  const double after = CpuSeconds() - cpu_at_1s;
  std::printf(
      "a frame of 20,000 rays at 741x500: %.2f s CPU in its first 300 ms; socket closed, CPU quiet %.2f s "
      "later; %.3f s CPU from 1 to 1.5 s after the close\n",
      rendering_cpu, quiet_at_s, after);
  ASSERT_GT(rendering_cpu, 0.05);
  EXPECT_LT(after, std::min(0.05, 0.1 * rendering_cpu / 0.3 * 0.5));
}

}  // namespace
}  // namespace lgtsim
