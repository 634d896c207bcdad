// lgtsim animate: the eye paths (app/animation.h) and, end to end, that each
// frame of the PNG folder, the MP4 and the GIF is the `render` of that
// frame's eye flags (as the sidecar lists them).
#include <gtest/gtest.h>

#include <OpenImageIO/imageio.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <thread>

#include "app/animation.h"
#include "core/error.h"
#include "core/image.h"
#include "core/text_io.h"
#include "test_util.h"

namespace lgtsim {
namespace {

namespace fs = std::filesystem;
using cli::EyeFlags;
using nlohmann::json;

std::string Value(const EyeFlags& f, const std::string& flag) {
  for (const auto& [k, v] : f)
    if (k == flag) return v;
  return "(absent)";
}

TEST(AnimationPath, SweepPullAndPupilChangeStepEvenly) {
  const EyeFlags base = {{"--sphere", "-1"}, {"--amplitude", "4"}};
  const auto sweep = cli::AccommodationSweep(base, 4, 5);
  ASSERT_EQ(sweep.size(), 5u);
  for (int k = 0; k < 5; ++k) {
    EXPECT_EQ(Value(sweep[k], "--accommodation"), std::to_string(k));
    EXPECT_EQ(Value(sweep[k], "--sphere"), "-1");  // the base's flags are kept
  }
  // 2 m -> 0.5 m: 0.5 D, 1.25 D, 2 D (even in diopters, not in metres).
  const auto pull = cli::FocusPull(base, 2, 0.5, 3);
  EXPECT_EQ(Value(pull[0], "--focus"), "2");
  EXPECT_EQ(Value(pull[1], "--focus"), "0.8");
  EXPECT_EQ(Value(pull[2], "--focus"), "0.5");
  const auto pupil = cli::PupilChange({}, 2, 8, 4);
  EXPECT_EQ(Value(pupil[1], "--pupil"), "4");
  EXPECT_EQ(Value(pupil[3], "--pupil"), "8");
  EXPECT_EQ(cli::PupilChange({}, 3, 6, 1).size(), 1u);
  EXPECT_THROW(cli::PupilChange({}, 3, 6, 0), Error);
  EXPECT_THROW(cli::PupilChange({}, 3, 6, cli::kMaxFrames + 1), Error);
  // The shortest text reads back as the same double.
  for (double v : {0.1, 1.0 / 3, 2.5e-7, -12.75}) EXPECT_EQ(std::stod(cli::ShortestText(v)), v);
}

TEST(AnimationPath, KeyframesInterpolateNumbersAndSwitchText) {
  const json doc = json::parse(R"({"keyframes": [
      {"pupil": 2, "sphere": 0},
      {"frames": 2, "pupil": 4, "sphere": 1},
      {"seconds": 0.25, "adapting_field": 30, "wearing": "-1 0 x 0"}]})");
  const auto frames = cli::KeyframePath({{"--adapting-field", "60"}}, doc, 12, "k.json");
  ASSERT_EQ(frames.size(), 1u + 2 + 3);  // 0.25 s at 12 fps: 3 frames
  EXPECT_EQ(Value(frames[0], "--pupil"), "2");
  EXPECT_EQ(Value(frames[1], "--pupil"), "3");
  EXPECT_EQ(Value(frames[1], "--sphere"), "0.5");
  EXPECT_EQ(Value(frames[2], "--pupil"), "4");
  EXPECT_EQ(Value(frames[3], "--pupil"), "4");            // held
  EXPECT_EQ(Value(frames[3], "--adapting-field"), "50");  // from the command line's 60 to 30 in 3 frames
  EXPECT_EQ(Value(frames[4], "--wearing"), "(absent)");   // text changes at its keyframe
  EXPECT_EQ(Value(frames[5], "--wearing"), "-1 0 x 0");
  EXPECT_EQ(Value(frames[5], "--adapting-field"), "30");
  // Each frame parses as render's eye flags would.
  for (const auto& f : frames) EXPECT_NO_THROW(cli::ParseEyeFlags(f, "frame"));
}

void ExpectRefused(const std::string& text, const std::string& needle) {
  try {
    cli::KeyframePath({}, json::parse(text), 24, "k.json");
    ADD_FAILURE() << "accepted: " << text;
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
  }
}

TEST(AnimationPath, KeyframesRefuseWhatTheyCannotMean) {
  ExpectRefused(R"([])", "at least one");
  ExpectRefused(R"([{"spere": 1}])", "unknown key 'spere'");
  ExpectRefused(R"([{"frames": 3, "sphere": 1}])", "the first keyframe is frame 0");
  ExpectRefused(R"([{"sphere": 1}, {"sphere": 2}])", "give \"frames\"");
  ExpectRefused(R"([{"sphere": 1}, {"frames": 0, "sphere": 2}])", "whole number of frames");
  ExpectRefused(R"([{"sphere": 1}, {"frames": 1.5, "sphere": 2}])", "whole number of frames");
  ExpectRefused(R"([{"sphere": 1}, {"frames": 1e12, "sphere": 2}])", "whole number of frames");
  ExpectRefused(R"([{"sphere": 1}, {"seconds": 0.001, "sphere": 2}])", "whole number of frames");
  ExpectRefused(R"([{"sphere": 1}, {"frames": 5000}, {"frames": 5000}])", "more than 7200 frames");
  ExpectRefused(R"([{"sphere": 1}, {"frames": 2, "cylinder": 2}])", "no earlier value");
  ExpectRefused(R"([{"sphere": 1}, {"frames": 2, "sphere": 1e20}])", "keyframe 2: --sphere");
  ExpectRefused(R"([{"sphere": true}])", "must be a number or text");
  EXPECT_THROW(cli::ParsePixelPair("1,2:3", {100, 100}, "--focus-pull"), Error);
  EXPECT_THROW(cli::ParsePixelPair("1,2:300,4", {100, 100}, "--focus-pull"), Error);
  EXPECT_EQ(cli::ParsePixelPair("1,2:30,4", {100, 100}, "--focus-pull").second, cv::Point(30, 4));
  EXPECT_THROW(cli::ParseNumberPair("3", "--pupil-change"), Error);
}

// Mean absolute difference of two CV_8UC3 images, in 8-bit levels.
double MeanAbs(const cv::Mat& a, const cv::Mat& b) {
  const cv::Scalar m = cv::mean(cv::abs(cv::Mat_<cv::Vec3f>(a) - cv::Mat_<cv::Vec3f>(b)));
  return (m[0] + m[1] + m[2]) / 3;
}

std::vector<cv::Mat> DecodeMp4(const std::string& path) {
  cv::VideoCapture in(path, cv::CAP_FFMPEG);
  std::vector<cv::Mat> frames;
  cv::Mat bgr, rgb;
  while (in.read(bgr)) {
    cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
    frames.push_back(rgb.clone());
  }
  return frames;
}

std::vector<cv::Mat> DecodeGif(const std::string& path) {
  auto in = OIIO::ImageInput::open(path);
  std::vector<cv::Mat> frames;
  if (!in) return frames;
  for (int k = 0; in->seek_subimage(k, 0); ++k) {
    cv::Mat rgb(in->spec().height, in->spec().width, CV_8UC3);
    if (!in->read_image(k, 0, 0, 3, OIIO::TypeDesc::UINT8, rgb.data)) break;
    frames.push_back(rgb);
  }
  return frames;
}

// `render` of frame k's eye flags, as the sidecar lists them, as 8-bit sRGB.
cv::Mat RenderOfFrame(const json& sidecar, int k, const std::string& common, const fs::path& dir) {
  std::string eye;
  for (const json& a : sidecar["frames"][k]["eye_flags"]) eye += "'" + a.get<std::string>() + "' ";
  const fs::path out = dir / ("render" + std::to_string(k) + ".png"), log = dir / "render_log.txt";
  EXPECT_EQ(testing::RunLgtsim("-q render " + common + eye + "-o " + out.string(), log.string()), 0)
      << testing::ReadText(log);
  return ReadEightBit(out.string());
}

cv::Mat PngFrame(const fs::path& folder, int k) {
  char name[32];
  std::snprintf(name, sizeof name, "frame_%05d.png", k);
  return ReadEightBit((folder / name).string());
}

const std::string kWindow = " --depth-scale 0.4 --crop 300,180,160,120 ";

// Keyframes (a myope's sphere 0 -> 3 D, pupil 3 -> 7 mm) on a 160x120 window
// of Motorcycle, 4 frames, into a PNG folder, an MP4 and a GIF in one run;
// each frame against `render` of the flags the sidecar lists for it.
TEST(Animate, EveryFrameIsTheRenderOfItsEye) {
  const fs::path dir = testing::TempDir("animate");
  const std::string common = "--scene " + testing::MotorcycleDir() + kWindow;
  WriteTextFile((dir / "path.json").string(),
                R"({"keyframes": [{"sphere": 0, "pupil": 3}, {"frames": 3, "sphere": 3, "pupil": 7}]})");
  const std::string log = (dir / "log.txt").string();
  ASSERT_EQ(testing::RunLgtsim("animate " + common + "--keyframes " + (dir / "path.json").string() + " -o " +
                                   (dir / "frames/").string() + " -o " + (dir / "v.mp4").string() + " -o " +
                                   (dir / "v.gif").string(),
                               log),
            0)
      << testing::ReadText(log);
  const json sidecar = ReadJsonFile((dir / "v.mp4.json").string());
  ASSERT_EQ(sidecar["frames"].size(), 4u);
  EXPECT_EQ(sidecar["frames"][2]["eye_flags"], json({"--pupil", "5.666666666666666", "--sphere", "2"}));
  std::vector<cv::Mat> renders;
  for (int k = 0; k < 4; ++k) {
    renders.push_back(RenderOfFrame(sidecar, k, common, dir));
    // A PNG frame is the render's PNG, pixel for pixel (the same encoding).
    EXPECT_EQ(testing::MaxAbsDiff(PngFrame(dir / "frames", k), renders[k]), 0) << k;
  }
  const std::vector<cv::Mat> mp4 = DecodeMp4((dir / "v.mp4").string()),
                             gif = DecodeGif((dir / "v.gif").string());
  ASSERT_EQ(mp4.size(), 4u);
  ASSERT_EQ(gif.size(), 4u);
  for (int k = 0; k < 4; ++k) {
    ASSERT_EQ(mp4[k].size(), renders[k].size());
    ASSERT_EQ(gif[k].size(), renders[k].size());
    // Codec loss. MP4: H.264 at the default --quality 55 (x264 CRF 23),
    // 4:2:0 chroma and limited-range YUV; measured 3.3-6.6 levels mean
    // absolute error (of 255) over these frames, about 2 of them a darkening
    // bias. GIF: a 256-colour palette per frame; measured 3.3. The bounds (8.5
    // and 4.5) leave room for other encoder builds, and stay below the 9.7+
    // levels that separate a frame from its neighbour's render; that frame k
    // is nearer its own render than any other frame's (next) is the sharper check.
    const double mp4_err = MeanAbs(mp4[k], renders[k]), gif_err = MeanAbs(gif[k], renders[k]);
    EXPECT_LT(mp4_err, 8.5) << "frame " << k;
    EXPECT_LT(gif_err, 4.5) << "frame " << k;
    for (int j = 0; j < 4; ++j) {
      if (j == k) continue;
      EXPECT_LT(mp4_err, MeanAbs(mp4[k], renders[j])) << "mp4 frame " << k << " is closer to render " << j;
      EXPECT_LT(gif_err, MeanAbs(gif[k], renders[j])) << "gif frame " << k << " is closer to render " << j;
    }
    std::printf("frame %d: mean error mp4 %.3f, gif %.3f levels; to the next frame's render %.3f, %.3f\n", k,
                mp4_err, gif_err, MeanAbs(mp4[k], renders[(k + 1) % 4]),
                MeanAbs(gif[k], renders[(k + 1) % 4]));
  }
  // --quality: the same frames at 20 (CRF 41), the default 55 (CRF 23) and 95
  // (CRF 3). Each step is closer to the renders over the four frames: the
  // mean error must fall by at least a quarter from one to the next. Measured
  // 12.1, 4.5 and 2.2 levels (2.2 KB, 6.6 KB, 32 KB); what stays at the top is
  // 4:2:0 chroma and limited-range YUV. A quarter leaves room for other x264
  // builds while asking for a clear ordering.
  double err[3] = {0, 0, 0};
  const int qualities[3] = {20, 55, 95};
  for (int q = 0; q < 3; ++q) {
    const fs::path mp4q = dir / ("q" + std::to_string(qualities[q]) + ".mp4");
    ASSERT_EQ(testing::RunLgtsim("animate " + common + "--keyframes " + (dir / "path.json").string() +
                                     " --no-sidecar --quality " + std::to_string(qualities[q]) + " -o " +
                                     mp4q.string(),
                                 log),
              0)
        << testing::ReadText(log);
    const std::vector<cv::Mat> decoded = DecodeMp4(mp4q.string());
    ASSERT_EQ(decoded.size(), 4u);
    for (int k = 0; k < 4; ++k) err[q] += MeanAbs(decoded[k], renders[k]) / 4;
    std::printf("--quality %d: mean error %.3f levels, %ju bytes\n", qualities[q], err[q],
                static_cast<uintmax_t>(fs::file_size(mp4q)));
  }
  EXPECT_LT(err[1], 0.75 * err[0]);
  EXPECT_LT(err[2], 0.75 * err[1]);
  fs::remove_all(dir);
}

// A focus pull from the motorcycle (pixel 370,300) to the wall (30,30) for a
// -1 D hyperope: the first and last frames are `render --focus` at those
// pixels' depths, and the accommodation falls by the pull's diopters.
TEST(Animate, FocusPullAccommodatesToEachPixelsDepth) {
  const fs::path dir = testing::TempDir("animate_pull");
  const std::string common = "--scene " + testing::MotorcycleDir() + kWindow;
  const std::string log = (dir / "log.txt").string();
  ASSERT_EQ(testing::RunLgtsim("animate " + common +
                                   "--sphere -1 --pupil 6 --age 20 --focus-pull 370,300:30,30 "
                                   "--frames 3 -o " +
                                   (dir / "frames/").string(),
                               log),
            0)
      << testing::ReadText(log);
  const json sidecar = ReadJsonFile((dir / "frames.json").string());
  ASSERT_EQ(sidecar["frames"].size(), 3u);
  for (int k : {0, 2})
    EXPECT_EQ(testing::MaxAbsDiff(PngFrame(dir / "frames", k), RenderOfFrame(sidecar, k, common, dir)), 0);
  // a = 1/d - S within the amplitude (12.5 D at 20): 1/d from about 1.04 D to 0.52 D (depth-scale 0.4).
  const double a0 = sidecar["frames"][0]["accommodation_D"], a2 = sidecar["frames"][2]["accommodation_D"];
  EXPECT_NEAR(a0, 1 + 1 / std::stod(sidecar["frames"][0]["eye_flags"].back().get<std::string>()), 1e-9);
  EXPECT_GT(a0 - a2, 0.3);
  fs::remove_all(dir);
}

// Through a worn lens, with --lca and --diffraction: every frame is still
// `render` of its eye, pixel for pixel. (--lca and --diffraction were taken
// for per-frame eye flags and refused; the scene seen through the lens was
// written back into the held scene, so each frame saw it through one more lens:
// frame 2 of 3 differed from its render by up to 105 levels of 255.)
TEST(Animate, FramesThroughAWornLensWithLcaAndDiffractionAreTheirRenders) {
  const fs::path dir = testing::TempDir("animate_worn");
  const std::string common = "--scene " + testing::MotorcycleDir() + kWindow + "--lca --diffraction ";
  const std::string log = (dir / "log.txt").string();
  ASSERT_EQ(testing::RunLgtsim("animate " + common +
                                   "--wearing -1 --sphere -1.5 --pupil-change 3:5 --frames 3 -o " +
                                   (dir / "frames/").string(),
                               log),
            0)
      << testing::ReadText(log);
  const json sidecar = ReadJsonFile((dir / "frames.json").string());
  ASSERT_EQ(sidecar["frames"].size(), 3u);
  for (int k = 0; k < 3; ++k)
    EXPECT_EQ(testing::MaxAbsDiff(PngFrame(dir / "frames", k), RenderOfFrame(sidecar, k, common, dir)), 0)
        << k;
  fs::remove_all(dir);
}

// The names in `dir`, hidden ones included.
std::vector<std::string> Names(const fs::path& dir) {
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(dir)) names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  return names;
}

// A hidden temporary folder holding at least `frames` finished PNG frames.
// The signal taken by one thread while another keeps writing files into a
// registered folder (as animate's next frame is written while the signal
// arrives): the handler empties the folder until it is gone. Before, one
// pass then rmdir left the folder behind whenever a file came in between
// (seen once, under load, in a fresh clone's Animate.SignalMidWrite...).
TEST(Animate, SignalRemovesAFolderAnotherThreadIsStillFilling) {
  const fs::path dir = fs::temp_directory_path() / ("lgtsim_signal_folder_" + std::to_string(getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const fs::path folder = dir / ".frames.tmp";
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    RemoveTemporariesOnSignal();
    fs::create_directory(folder);
    RegisteredTemporary registered(folder, TemporaryKind::kFolder);
    std::thread writer([&] {
      for (long i = 0;; ++i) {  // a file every 100 us; none once the folder is gone
        std::FILE* f = std::fopen((folder / ("frame_" + std::to_string(i))).c_str(), "w");
        if (f) std::fclose(f);
        std::this_thread::sleep_for(std::chrono::microseconds(100));
      }
    });
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    raise(SIGTERM);  // taken by this thread; the writer goes on meanwhile
    _exit(3);        // not reached
  }
  int status = 0;
  ASSERT_EQ(waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFSIGNALED(status)) << "status " << status;
  EXPECT_EQ(WTERMSIG(status), SIGTERM);
  EXPECT_FALSE(fs::exists(folder));
  fs::remove_all(dir);
}

bool HasPartialFolder(const fs::path& dir, int frames) {
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string name = e.path().filename().string();
    if (name.rfind(".frames.tmp", 0) != 0 || !e.is_directory()) continue;
    int n = 0;
    for (const auto& f : fs::directory_iterator(e.path()))
      n += f.path().filename().string().rfind("frame_", 0) == 0;
    if (n >= frames) return true;
  }
  return false;
}

// SIGTERM (and SIGINT) mid-write: the process ends by the signal, the hidden
// temporaries of the PNG folder (with the frames already in it), the MP4, the
// GIF and their sidecars are gone, and the existing MP4 and GIF it was
// replacing are untouched.
TEST(Animate, SignalMidWriteLeavesNothingPartial) {
  for (const int sig : {SIGTERM, SIGINT}) {
    const fs::path dir = testing::TempDir("animate_signal" + std::to_string(sig));
    WriteTextFile((dir / "v.mp4").string(), "the old video");
    WriteTextFile((dir / "v.gif").string(), "the old gif");
    const std::vector<std::string> before = Names(dir);
    const std::string frames = (dir / "frames/").string(), mp4 = (dir / "v.mp4").string(),
                      gif = (dir / "v.gif").string(), scene = testing::MotorcycleDir();
    std::vector<std::string> args = {LGTSIM_BINARY,
                                     "-q",
                                     "animate",
                                     "--scene",
                                     scene,
                                     "--depth-scale",
                                     "0.4",
                                     "--crop",
                                     "300,180,160,120",
                                     "--pupil-change",
                                     "2:8",
                                     "--frames",
                                     "7200",
                                     "-o",
                                     frames,
                                     "-o",
                                     mp4,
                                     "-o",
                                     gif};
    std::vector<char*> argv;
    for (std::string& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    const pid_t pid = fork();
    ASSERT_GE(pid, 0);
    if (pid == 0) {
      execv(argv[0], argv.data());
      _exit(127);
    }
    // Some frames in: every output's temporary exists (frames go to all three in turn).
    const auto start = std::chrono::steady_clock::now();
    while (!HasPartialFolder(dir, 3) && std::chrono::steady_clock::now() - start < std::chrono::seconds(120))
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    const bool mid_write = HasPartialFolder(dir, 3);
    ASSERT_EQ(kill(pid, sig), 0);
    int status = 0;
    ASSERT_EQ(waitpid(pid, &status, 0), pid);
    EXPECT_TRUE(mid_write) << "no partial PNG folder seen within 120 s";
    ASSERT_TRUE(WIFSIGNALED(status)) << "status " << status;  // ended by the signal, as the shell expects
    EXPECT_EQ(WTERMSIG(status), sig);
    EXPECT_EQ(Names(dir), before) << "signal " << sig;  // nothing partial, hidden or not
    EXPECT_EQ(testing::ReadText(mp4), "the old video");
    EXPECT_EQ(testing::ReadText(gif), "the old gif");
    fs::remove_all(dir);
  }
}

}  // namespace
}  // namespace lgtsim
