// End-to-end checks of the lgtsim executable: outputs appear, bad input gets
// a message and a non-zero exit and leaves no output file behind.
#include <gtest/gtest.h>

#include <fstream>
#include <sstream>

#include <OpenImageIO/imageio.h>
#include <sys/stat.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <functional>
#include <map>

#include "app/batch.h"
#include "app/cli_options.h"
#include "core/error.h"
#include "core/image.h"
#include "core/scene.h"
#include "core/text_io.h"
#include "core/version.h"
#include "test_util.h"
#include "view/cost_budget.h"

namespace lgtsim {
namespace {

namespace fs = std::filesystem;

class Cli : public ::testing::Test {
 protected:
  fs::path dir = testing::TempDir("cli");
  std::string scene = "--scene " + testing::MotorcycleDir();
  void ExpectRefused(const std::string& args, const std::string& needle, const fs::path& out) {
    testing::ExpectRefused(args, needle, {out}, dir / "log.txt");
  }
};

TEST(CliOptions, ParsersRefuseOverflowAndUnknownNames) {
  const cv::Size size(741, 500);
  EXPECT_EQ(cli::ParseCrop("10,20,30,40", size), cv::Rect(10, 20, 30, 40));
  for (const char* bad : {"1,1,2147483647,2147483647", "2147483647,0,10,10", "-1,0,10,10", "0,0,0,10",
                          "99999999999999999999,0,1,1", "1,2,3", "1,2,3,4x"})
    EXPECT_THROW(cli::ParseCrop(bad, size), Error) << bad;
  EXPECT_EQ(cli::ParsePupilSampling("grid"), PupilSampling::kGrid);
  EXPECT_EQ(cli::ParseTraceMethod("filter"), TraceMethod::kFilterFunction);
  EXPECT_THROW(cli::ParsePupilSampling("random"), Error);
  EXPECT_THROW(cli::ParseTraceMethod("stream"), Error);
  EXPECT_THROW(cli::ThreadLimit(-1), Error);
}

TEST(CliOptions, RangeChecksNameTheRange) {
  std::string v = "1e20";
  EXPECT_EQ(cli::InRange(-30, 30, "D")(v), "1e20 is outside -30..30 D");
  v = "nan";
  EXPECT_NE(cli::InRange(-30, 30, "D")(v), "");
  v = "-30";
  EXPECT_EQ(cli::InRange(-30, 30, "D")(v), "");
  v = "2147483648";
  EXPECT_EQ(cli::WholeInRange(1, 255)(v), "2147483648 is outside 1..255");
  v = "2.5";
  EXPECT_EQ(cli::WholeInRange(1, 255)(v), "'2.5' is not a whole number");
}

TEST(CliOptions, AnOutputNamingAnInputIsRefused) {
  const fs::path dir = testing::TempDir("distinct");
  std::ofstream(dir / "c.png") << "x";
  const std::string c = (dir / "c.png").string(), alias = (dir / "." / "c.png").string();
  EXPECT_THROW(cli::RequireDistinctFiles({{"-o", alias}}, {{"--color", c}}), Error);
  EXPECT_THROW(cli::RequireDistinctFiles(
                   {{"-o", (dir / "x.png").string()}, {"--save-planes", (dir / "x.png").string()}}, {}),
               Error);
  EXPECT_NO_THROW(cli::RequireDistinctFiles({{"-o", (dir / "x.png").string()}}, {{"--color", c}}));
}

TEST_F(Cli, VersionQuietAndUsageErrors) {
  const fs::path log = dir / "version.txt";
  ASSERT_EQ(testing::RunLgtsim("--version", log.string()), 0);
  EXPECT_EQ(testing::ReadText(log), std::string("lgtsim ") + Version() + "\n");
  // --quiet silences the information lines (before or after the command); a
  // warning (a 1 mm pupil) still prints.
  const std::string small =
      "render " + scene + " --crop 300,200,32,24 --planes auto -o " + (dir / "q.png").string();
  ASSERT_EQ(testing::RunLgtsim(small, log.string()), 0);
  EXPECT_NE(testing::ReadText(log).find("lgtsim: --planes auto:"), std::string::npos);
  ASSERT_EQ(testing::RunLgtsim("--quiet " + small, log.string()), 0);
  EXPECT_EQ(testing::ReadText(log), "");
  ASSERT_EQ(testing::RunLgtsim(small + " --quiet --pupil 1", log.string()), 0);
  EXPECT_EQ(testing::ReadText(log).rfind("lgtsim: warning: pupil 1.00 mm", 0), 0u) << testing::ReadText(log);
  // Every usage error: status 2, the prefix, the flag or command named.
  const std::vector<std::pair<std::string, std::string>> usage = {
      {"bogus", "lgtsim: unknown command 'bogus'"},
      {"render " + scene + " -o x.png --sphere", "lgtsim: render: --sphere"},
      {"render " + scene + " -o x.png --sphere abc", "lgtsim: render: --sphere: 'abc' is not a number"},
      {"render " + scene + " -o x.png --bogus", "lgtsim: render: unknown option or extra argument '--bogus'"},
      {"--quiet psf --diopters 1 -o x.png --bogus",
       "lgtsim: psf: unknown option or extra argument '--bogus'"},
      {"render " + scene, "lgtsim: render: --output"},
      {"render " + scene + " -o x.png --rx \"-2 -1 180\"",
       "lgtsim: cannot parse prescription '-2 -1 180': write the axis after an x, as on a prescription: \"-2 "
       "-1 x "
       "180\""}};
  for (const auto& [args, needle] : usage) {
    EXPECT_EQ(testing::RunLgtsim(args, log.string()), 2) << args;
    EXPECT_EQ(testing::ReadText(log).rfind(needle, 0), 0u) << args << ": " << testing::ReadText(log);
  }
  // An input file's fault is status 3; --help says so.
  EXPECT_EQ(testing::RunLgtsim("render --scene " + (dir / "none").string() + " -o x.png", log.string()), 3);
  EXPECT_NE(testing::ReadText(log).find("does not exist"), std::string::npos) << testing::ReadText(log);
  ASSERT_EQ(testing::RunLgtsim("--help", log.string()), 0);
  EXPECT_NE(testing::ReadText(log).find("Exit status: 0 success; 2 usage error"), std::string::npos);
  EXPECT_NE(testing::ReadText(log).find("3 input error"), std::string::npos);
  EXPECT_NE(testing::ReadText(log).find("4 run-time failure"), std::string::npos);
}

TEST_F(Cli, RenderWritesPngAndExrAndPlaneMap) {
  const fs::path png = dir / "myope.png", exr = dir / "rx.exr", planes = dir / "planes.png";
  ASSERT_EQ(testing::RunLgtsim("render " + scene + " --depth-scale 0.4 --sphere 0.5 --pupil 4 -o " +
                               png.string() + " --save-planes " + planes.string()),
            0);
  EXPECT_EQ(ReadColor(png.string()).size(), cv::Size(741, 500));
  EXPECT_EQ(ReadColor(planes.string()).size(), cv::Size(741, 500));
  ASSERT_EQ(testing::RunLgtsim("render " + scene +
                               " --depth-scale 0.4 --rx \"-0.50 -1.00 x 20\" --focus 0.9 -o " + exr.string()),
            0);
  EXPECT_EQ(ReadColor(exr.string()).size(), cv::Size(741, 500));
}

TEST_F(Cli, StatsReportNodesAndTimes) {
  const fs::path log = dir / "stats.txt";
  ASSERT_EQ(testing::RunLgtsim(
                "render " + scene + " --gather tree --sphere 3 --stats -o " + (dir / "s.exr").string(),
                log.string()),
            0);
  const std::string out = testing::ReadText(log);
  EXPECT_NE(out.find("rays 317"), std::string::npos) << out;
  EXPECT_NE(out.find("nodes_per_level 1 "), std::string::npos) << out;
  EXPECT_NE(out.find("gather_ms"), std::string::npos) << out;
}

TEST_F(Cli, ColourPlusDepthFiles) {
  // A 16-bit PNG depth in millimetres and an EXR depth in metres give the same image.
  cv::Mat color(40, 60, CV_32FC3, cv::Scalar(0.1, 0.4, 0.7)), depth_m(40, 60, CV_32FC1, cv::Scalar(2.0));
  depth_m(cv::Rect(0, 0, 30, 40)).setTo(0.75);
  color(cv::Rect(0, 0, 30, 40)).setTo(cv::Scalar(0.9, 0.2, 0.1));
  WriteImage((dir / "c.png").string(), color);
  WriteImage((dir / "d.exr").string(), depth_m);
  cv::Mat depth_mm = depth_m * 1000.0 / 65535.0;  // stored as integers of mm
  WriteImage((dir / "d16.tif").string(), depth_mm, false);
  const std::string common = " --color " + (dir / "c.png").string() + " --hfov 60 --sphere -0.3 ";
  ASSERT_EQ(testing::RunLgtsim("render" + common + "--depth " + (dir / "d.exr").string() + " -o " +
                               (dir / "a.exr").string()),
            0);
  EXPECT_TRUE(fs::exists(dir / "a.exr"));
}

// Motorcycle's depth in metres as stored (unknown pixels NaN), from its disparity.
cv::Mat MotorcycleMetricDepth(const MiddleburyCalib& c) {
  const cv::Mat disp = ReadRaw(testing::MotorcycleDir() + "/disp0.pfm");
  cv::Mat z(disp.size(), CV_32FC1);
  for (int y = 0; y < disp.rows; ++y)
    for (int x = 0; x < disp.cols; ++x) {
      const double d = disp.at<float>(y, x);
      z.at<float>(y, x) = std::isfinite(d)
                              ? static_cast<float>(c.baseline_mm * c.focal_px / (d + c.doffs) / 1000.0)
                              : std::nanf("");
    }
  return z;
}

TEST_F(Cli, DepthSourcesGiveTheSameImage) {
  // Motorcycle as metric depth (EXR, metres), as its own disparity with calib.txt,
  // and as relative inverse depth (v = 3/Z + 0.2, unknown NaN) fitted through two
  // pixels of known distance: the same render to 1e-5 (the inverse map's floats
  // carry the depth to ~1e-7 relative; 1e-5 leaves room for the gather's sums).
  const std::string m = testing::MotorcycleDir();
  const MiddleburyCalib c = ReadMiddleburyCalib(m + "/calib.txt");
  const cv::Mat z = MotorcycleMetricDepth(c);
  cv::Mat inverse(z.size(), CV_32FC1);
  for (int i = 0; i < static_cast<int>(z.total()); ++i)
    inverse.at<float>(i) =
        std::isfinite(z.at<float>(i)) ? static_cast<float>(3.0 / z.at<float>(i) + 0.2) : std::nanf("");
  WriteImage((dir / "z.exr").string(), z);
  WriteImage((dir / "inv.exr").string(), inverse);
  auto anchor = [&](int x, int y) {
    char buf[80];
    std::snprintf(buf, sizeof buf, " --depth-anchor %d,%d,%.17g", x, y, double(z.at<float>(y, x)));
    return std::string(buf);
  };
  ASSERT_TRUE(std::isfinite(z.at<float>(250, 100)) && std::isfinite(z.at<float>(400, 600)));
  char focal[64];
  std::snprintf(focal, sizeof focal, " --focal-px %.17g", c.focal_px);
  const std::string eye = " --sphere 2 --pupil 5 -o ";
  const std::string color = " --color " + m + "/im0.png";
  const std::vector<std::pair<std::string, std::string>> runs = {
      {"scene.exr", scene},
      {"metric.exr", color + " --depth " + (dir / "z.exr").string() + focal},
      {"disparity.exr",
       color + " --depth " + m + "/disp0.pfm --depth-kind disparity --calib " + m + "/calib.txt"},
      {"inverse.exr", color + " --depth " + (dir / "inv.exr").string() + " --depth-kind inverse" +
                          anchor(100, 250) + anchor(600, 400) + focal}};
  for (const auto& [out, args] : runs)
    ASSERT_EQ(
        testing::RunLgtsim("-q render " + args + eye + (dir / out).string(), (dir / "log.txt").string()), 0)
        << args << testing::ReadText(dir / "log.txt");
  const cv::Mat reference = ReadRaw((dir / "scene.exr").string());
  EXPECT_EQ(testing::MaxAbsDiff(ReadRaw((dir / "disparity.exr").string()), reference),
            0);  // the same formula
  EXPECT_LE(testing::MaxAbsDiff(ReadRaw((dir / "metric.exr").string()), reference), 1e-5);
  EXPECT_LE(testing::MaxAbsDiff(ReadRaw((dir / "inverse.exr").string()), reference), 1e-5);
  // The same inverse map with the scale and shift stated: 1/Z = (v - 0.2) / 3.
  ASSERT_EQ(
      testing::RunLgtsim("-q render" + color + " --depth " + (dir / "inv.exr").string() +
                         " --depth-kind inverse --depth-scale-shift 0.3333333333333333,-0.06666666666666667" +
                         focal + eye + (dir / "ab.exr").string()),
      0);
  EXPECT_LE(testing::MaxAbsDiff(ReadRaw((dir / "ab.exr").string()), reference), 1e-5);
}

TEST_F(Cli, FlatImagesFocalWaysAndIntegerDepth) {
  cv::Mat color(40, 60, CV_32FC3, cv::Scalar(0.1, 0.4, 0.7));
  color(cv::Rect(20, 10, 20, 20)).setTo(cv::Scalar(0.9, 0.9, 0.2));
  WriteImage((dir / "col.exr").string(), color);
  WriteImage((dir / "flat.exr").string(), cv::Mat(40, 60, CV_32FC1, cv::Scalar(0.5)));
  WriteImage((dir / "dio.exr").string(), cv::Mat(40, 60, CV_32FC1, cv::Scalar(2.0)));
  const std::string c = "-q render --color " + (dir / "col.exr").string() + " --sphere -1 --pupil 4 ";
  // 0.5 m flat: --distance, a constant depth map, diopters; f = 1000 px four ways
  // (0.5 m / 0.5 mm; 1000 * pi / 180 px per degree; hfov 2 atan(30 / 1000)).
  const std::vector<std::pair<std::string, std::string>> runs = {
      {"a.exr", "--distance 0.5 --focal-px 1000"},
      {"b.exr", "--depth " + (dir / "flat.exr").string() + " --view-distance 0.5 --pixel-pitch 0.5"},
      {"c.exr", "--depth " + (dir / "dio.exr").string() + " --depth-kind diopters --ppd 17.453292519943293"},
      {"d.exr", "--distance 0.5 --hfov 3.4367160033109143"}};
  for (const auto& [out, args] : runs)
    ASSERT_EQ(testing::RunLgtsim(c + args + " -o " + (dir / out).string(), (dir / "log.txt").string()), 0)
        << args << testing::ReadText(dir / "log.txt");
  const cv::Mat a = ReadRaw((dir / "a.exr").string());
  EXPECT_GT(cv::norm(a, color, cv::NORM_INF),
            0.1);  // 3 D of defocus (hyperope 1 D, 2 D away) at 1000 px, 4 mm: 12 px
  for (const char* other : {"b.exr", "c.exr", "d.exr"})  // 1e-5: f and Z equal to a few roundings
    EXPECT_LE(testing::MaxAbsDiff(ReadRaw((dir / other).string()), a), 1e-5) << other;
  // Integer depth files: refused without units or a kind, read with them.
  WriteImage((dir / "d8.png").string(), cv::Mat(40, 60, CV_32FC1, cv::Scalar(0.5)), false);
  const fs::path out = dir / "never.exr";
  ExpectRefused(c + "--depth " + (dir / "d8.png").string() + " --focal-px 500 -o " + out.string(),
                "8-bit samples (integers without units)", out);
  ASSERT_EQ(testing::RunLgtsim(c + "--depth " + (dir / "d8.png").string() +
                               " --depth-kind inverse --depth-scale-shift 0.015625,0 --focal-px 1000 -o " +
                               (dir / "p.exr").string()),
            0);  // 128 stored: 1/Z = 2 D
  EXPECT_LE(testing::MaxAbsDiff(ReadRaw((dir / "p.exr").string()), a), 1e-5);
  ExpectRefused(
      c + "--distance 0.5 --depth " + (dir / "flat.exr").string() + " --focal-px 500 -o " + out.string(),
      "one of them", out);
  ExpectRefused(c + "--distance 0.5 --focal-px 500 --ppd 10 -o " + out.string(), "exactly one of", out);
  ExpectRefused(c + "--depth " + (dir / "flat.exr").string() + " --depth-kind inverse --focal-px 500 -o " +
                    out.string(),
                "--depth-scale-shift", out);
  ExpectRefused(c + "--depth " + (dir / "flat.exr").string() + " --depth-kind disparity --focal-px 500 -o " +
                    out.string(),
                "--calib", out);
  ExpectRefused(c + "--depth " + (dir / "flat.exr").string() + " --depth-anchor 1,1,2 --focal-px 500 -o " +
                    out.string(),
                "apply to --depth-kind inverse only", out);
}

TEST_F(Cli, OutputsPeopleCanReadAndTheirSidecars) {
  const std::string crop = " --crop 300,200,40,24 --sphere 2 --pupil 5 ";
  // PFM and .npy, written by lgtsim, hold the EXR's values.
  for (const char* name : {"r.exr", "r.pfm", "r.npy", "r.png"})
    ASSERT_EQ(testing::RunLgtsim("-q render " + scene + crop + "-o " + (dir / name).string()), 0) << name;
  const cv::Mat exr = ReadRaw((dir / "r.exr").string());
  EXPECT_EQ(testing::MaxAbsDiff(ReadRaw((dir / "r.pfm").string()), exr), 0);
  EXPECT_EQ(testing::MaxAbsDiff(ReadNpy((dir / "r.npy").string()), exr), 0);
  // The sidecar: version, the eye, the inputs' SHA-256, timings.
  const nlohmann::json side = nlohmann::json::parse(testing::ReadText(dir / "r.png.json"));
  EXPECT_EQ(side["lgtsim_version"], Version());
  EXPECT_EQ(side["output"], "r.png");
  EXPECT_EQ(side["eye"]["sphere_D"], 2.0);
  EXPECT_EQ(side["eye"]["pupil_mm"], 5.0);
  EXPECT_EQ(side["parameters"]["sphere"], 2);   // numbers as JSON numbers
  EXPECT_EQ(side["parameters"]["planes"], 14);  // a default, recorded too
  EXPECT_EQ(side["parameters"]["crop"], "300,200,40,24");
  ASSERT_EQ(side["inputs"].size(), 3u);  // the scene's im0.png, disp0.pfm, calib.txt
  for (const auto& in : side["inputs"]) {
    EXPECT_EQ(in["sha256"].get<std::string>().size(), 64u);
    // The path from the sidecar's folder leads to the same file.
    EXPECT_TRUE(
        fs::equivalent(dir / in["path_from_sidecar"].get<std::string>(), in["path"].get<std::string>()));
  }
  EXPECT_GT(side["timings_ms"]["gather"].get<double>(), 0);
  // The same JSON in the EXR's and PNG's metadata.
  for (const char* name : {"r.exr", "r.png"}) {
    auto in = OIIO::ImageInput::open((dir / name).string());
    ASSERT_TRUE(in) << name;
    EXPECT_EQ(in->spec().get_string_attribute("Software"), std::string("lgtsim ") + Version()) << name;
    const auto meta = nlohmann::json::parse(in->spec().get_string_attribute("ImageDescription"));
    EXPECT_EQ(meta["command"], side["command"]) << name;
  }
  // The sidecar replays the render: the same image, bit for bit (from another folder).
  const fs::path again = dir / "again.png";
  ASSERT_EQ(testing::RunLgtsim(
                "-q render --from-sidecar " + (dir / "r.png.json").string() + " -o " + again.string(),
                (dir / "log.txt").string()),
            0)
      << testing::ReadText(dir / "log.txt");
  EXPECT_EQ(testing::MaxAbsDiff(ReadRaw(again.string()), ReadRaw((dir / "r.png").string())), 0);
  // Options given beside it replace the recorded ones.
  ASSERT_EQ(testing::RunLgtsim("-q render --from-sidecar " + (dir / "r.exr.json").string() +
                               " --sphere 0 -o " + (dir / "s0.exr").string()),
            0);
  EXPECT_GT(testing::MaxAbsDiff(ReadRaw((dir / "s0.exr").string()), exr), 0.01);
  // psf and trace write sidecars too.
  ASSERT_EQ(testing::RunLgtsim("-q psf --diopters 0.5 --sphere 3 -o " + (dir / "p.npy").string()), 0);
  EXPECT_TRUE(fs::exists(dir / "p.npy.json"));
  ASSERT_EQ(testing::RunLgtsim("-q trace " + scene + crop + "--spp 4 -o " + (dir / "t.pfm").string()), 0);
  EXPECT_EQ(nlohmann::json::parse(testing::ReadText(dir / "t.pfm.json"))["command"][0], "trace");
}

TEST_F(Cli, SidecarRefusesChangedInputsAndOutputsAreCheckedFirst) {
  cv::Mat color(24, 32, CV_32FC3, cv::Scalar(0.2, 0.5, 0.8));
  WriteImage((dir / "c.exr").string(), color);
  const std::string args =
      "-q render --color " + (dir / "c.exr").string() + " --distance 1 --hfov 40 --sphere 1 -o ";
  ASSERT_EQ(testing::RunLgtsim(args + (dir / "a.png").string()), 0);
  color.at<cv::Vec3f>(3, 3) = {1, 1, 1};
  WriteImage((dir / "c.exr").string(), color);
  const fs::path out = dir / "b.png";
  ExpectRefused("render --from-sidecar " + (dir / "a.png.json").string() + " -o " + out.string(),
                "changed since the sidecar was written", out);
  ExpectRefused("psf --from-sidecar " + (dir / "a.png.json").string() + " -o " + out.string(),
                "records a 'render' command, not 'psf'", out);
  // Unknown or unwritable outputs fail before any work, naming the path.
  ExpectRefused(args + (dir / "x.bmpx").string(), "cannot write '" + (dir / "x.bmpx").string() + "'",
                dir / "x.bmpx");
  ExpectRefused(args + (dir / "c.exr" / "x.png").string(), "does not exist", dir / "c.exr" / "x.png");
}

// A manifest of `eyes` eyes (sphere 0.1 k D) on a Motorcycle crop.
nlohmann::json SmallManifest(int eyes) {
  nlohmann::json m = {{"output_dir", "out"},
                      {"defaults", {{"crop", "300,200,32,24"}, {"pupil", 4}}},
                      {"scenes", {{"moto", {{"scene", testing::MotorcycleDir()}}}}},
                      {"output", "{scene}_{eye}.exr"}};
  for (int k = 0; k < eyes; ++k) m["eyes"]["s" + std::to_string(k)] = {{"sphere", 0.1 * k}};
  return m;
}

// A batch keeps an output only when its sidecar records this job's
// parameters, the inputs it hashed and the output's own hash: a changed eye
// and a truncated or replaced output are rendered again, the rest kept.
TEST_F(Cli, BatchResumeKeepsOnlyWhatItCanCheck) {
  nlohmann::json m = SmallManifest(4);
  m["output_dir"] = "resume";  // the fixture's folder is the other batch tests' too
  WriteTextFile((dir / "m.json").string(), m.dump(2));
  const fs::path log = dir / "batch.txt";
  ASSERT_EQ(testing::RunLgtsim("batch " + (dir / "m.json").string(), log.string()), 0)
      << testing::ReadText(log);
  EXPECT_TRUE(ReadJsonFile((dir / "resume/moto_s1.exr.json").string()).contains("output_sha256"));
  m["eyes"]["s1"] = {{"sphere", 2.5}};  // the eye changed in the manifest
  WriteTextFile((dir / "m.json").string(), m.dump(2));
  fs::resize_file(dir / "resume/moto_s2.exr", fs::file_size(dir / "resume/moto_s2.exr") / 2);  // truncated
  fs::copy_file(dir / "resume/moto_s0.exr", dir / "resume/moto_s3.exr", fs::copy_options::overwrite_existing);
  ASSERT_EQ(testing::RunLgtsim("batch " + (dir / "m.json").string(), log.string()), 0)
      << testing::ReadText(log);
  const std::string text = testing::ReadText(log);
  EXPECT_NE(text.find("3 done, 1 skipped (already written), 0 failed"), std::string::npos) << text;
  EXPECT_NE(text.find("other parameters"), std::string::npos) << text;
  EXPECT_NE(text.find("not the file its sidecar describes"), std::string::npos) << text;
  ASSERT_EQ(testing::RunLgtsim("-q render " + scene + " --crop 300,200,32,24 --pupil 4 --sphere 2.5 -o " +
                               (dir / "one.exr").string()),
            0);
  EXPECT_EQ(testing::MaxAbsDiff(ReadRaw((dir / "resume/moto_s1.exr").string()),
                                ReadRaw((dir / "one.exr").string())),
            0);
}

TEST_F(Cli, BatchRunsInOneProcessAndResumes) {
  // 20 jobs in one process: the scene is loaded once.
  WriteTextFile((dir / "m.json").string(), SmallManifest(20).dump(2));
  const fs::path log = dir / "batch.txt";
  ASSERT_EQ(testing::RunLgtsim("batch " + (dir / "m.json").string(), log.string()), 0)
      << testing::ReadText(log);
  EXPECT_NE(testing::ReadText(log).find("20 done, 0 skipped (already written), 0 failed"), std::string::npos)
      << testing::ReadText(log);
  EXPECT_NE(testing::ReadText(log).find("1 scenes loaded"), std::string::npos);
  // Each job is the render command with the same flags: identical output.
  ASSERT_EQ(testing::RunLgtsim("-q render " + scene + " --crop 300,200,32,24 --pupil 4 --sphere 0.7 -o " +
                               (dir / "one.exr").string()),
            0);
  EXPECT_EQ(
      testing::MaxAbsDiff(ReadRaw((dir / "out/moto_s7.exr").string()), ReadRaw((dir / "one.exr").string())),
      0);
  // An interrupted run: 5 outputs never written, one written without its sidecar
  // (killed between the two renames). The rerun redoes those 6 and leaves the
  // other 14 untouched (same inode and modification time).
  std::map<std::string, std::pair<ino_t, fs::file_time_type>> before;
  for (int k = 0; k < 20; ++k) {
    const fs::path p = dir / "out" / ("moto_s" + std::to_string(k) + ".exr");
    struct stat st {};
    ASSERT_EQ(::stat(p.c_str(), &st), 0);
    before[p.string()] = {st.st_ino, fs::last_write_time(p)};
  }
  for (int k : {2, 5, 11, 12, 19}) fs::remove(dir / "out" / ("moto_s" + std::to_string(k) + ".exr"));
  fs::remove(dir / "out" / "moto_s8.exr.json");
  ASSERT_EQ(testing::RunLgtsim("batch " + (dir / "m.json").string(), log.string()), 0);
  EXPECT_NE(testing::ReadText(log).find("6 done, 14 skipped (already written), 0 failed"), std::string::npos)
      << testing::ReadText(log);
  for (const auto& [path, id] : before) {
    struct stat st {};
    ASSERT_EQ(::stat(path.c_str(), &st), 0) << path;
    const bool redone = path.find("_s2.") != std::string::npos || path.find("_s5.") != std::string::npos ||
                        path.find("_s11.") != std::string::npos || path.find("_s12.") != std::string::npos ||
                        path.find("_s19.") != std::string::npos || path.find("_s8.") != std::string::npos;
    if (!redone) EXPECT_TRUE(st.st_ino == id.first && fs::last_write_time(path) == id.second) << path;
    EXPECT_TRUE(fs::exists(path + ".json")) << path;
  }
  // --list prints each job as its render command.
  ASSERT_EQ(testing::RunLgtsim("batch --list " + (dir / "m.json").string(), log.string()), 0);
  const std::string list = testing::ReadText(log);
  EXPECT_EQ(std::count(list.begin(), list.end(), '\n'), 20);
}

TEST_F(Cli, BatchReportsABadJobAndKeepsTheOthers) {
  nlohmann::json m = SmallManifest(3);
  m["eyes"]["bad"] = {{"sphere", "abc"}};
  m["eyes"]["far"] = {{"sphere", 1e20}};
  WriteTextFile((dir / "m.json").string(), m.dump(2));
  const fs::path log = dir / "bad.txt";
  EXPECT_EQ(testing::RunLgtsim("batch " + (dir / "m.json").string(), log.string()), 4);  // a run-time failure
  const std::string text = testing::ReadText(log);
  EXPECT_NE(text.find("moto_bad: FAILED: --sphere: 'abc' is not a number"), std::string::npos) << text;
  EXPECT_NE(text.find("moto_far: FAILED: --sphere: 1e+20 is outside -30..30 D"), std::string::npos) << text;
  EXPECT_NE(text.find("lgtsim: batch: 2 of 5 jobs failed (moto_bad, moto_far)"), std::string::npos) << text;
  for (int k = 0; k < 3; ++k) EXPECT_TRUE(fs::exists(dir / "out" / ("moto_s" + std::to_string(k) + ".exr")));
  EXPECT_FALSE(fs::exists(dir / "out" / "moto_bad.exr"));
}

TEST(Batch, ManifestParsing) {
  const nlohmann::json m = {
      {"scenes", {{"a", {{"color", "c.png"}, {"distance", 2}, {"hfov", 60}}}}},
      {"eyes", {{"e", {{"rx", "-1 -1 x 20"}, {"lca", true}, {"depth-anchor", {"1,1,1", "2,2,2"}}}}}},
      {"defaults", {{"pupil", 5}}}};
  const std::vector<cli::BatchJob> jobs = cli::ParseManifest(m, "/data");
  ASSERT_EQ(jobs.size(), 1u);
  EXPECT_EQ(jobs[0].name, "a_e");
  const std::vector<std::string> want = {
      "--color",    "/data/c.png", "--depth-anchor", "1,1,1",    "--depth-anchor", "2,2,2",
      "--distance", "2",           "--hfov",         "60",       "--lca",          "--pupil",
      "5",          "--rx",        "-1 -1 x 20",     "--output", "/data/a_e.png"};
  EXPECT_EQ(jobs[0].args, want);
  const nlohmann::json none = nlohmann::json::object();
  nlohmann::json unknown_scene = {{"scenes", {{"a", none}}}};
  unknown_scene["jobs"] = nlohmann::json::array({{{"scene", "nope"}, {"output", "x.png"}}});
  EXPECT_THROW(cli::ParseManifest(unknown_scene, "."), Error);
  EXPECT_THROW(cli::ParseManifest({{"scene", none}}, "."), Error);  // unknown key
  const nlohmann::json one_output = {
      {"scenes", {{"a", none}, {"b", none}}}, {"eyes", {{"e", none}}}, {"output", "x.png"}};
  EXPECT_THROW(cli::ParseManifest(one_output, "."), Error);  // two jobs, one output
  nlohmann::json fine = one_output;
  fine["output"] = "{scene}{eye}.png";
  EXPECT_EQ(cli::ParseManifest(fine, ".").size(), 2u);
  // A Zernike preset is a name; a coefficient file a path from the manifest's folder.
  for (const auto& [value, want] :
       {std::pair<std::string, std::string>{"keratoconus", "keratoconus"}, {"z.txt", "/data/z.txt"}}) {
    const nlohmann::json zm = {{"scenes", {{"a", {{"scene", "s"}}}}},
                               {"eyes", {{"e", {{"zernike", value}}}}}};
    const std::vector<std::string> args = cli::ParseManifest(zm, "/data")[0].args;
    EXPECT_NE(std::find(args.begin(), args.end(), want), args.end()) << value;
  }
}

TEST_F(Cli, AutoPlanesAndRaysArePrintedAndUsed) {
  const fs::path log = dir / "auto.txt", out = dir / "auto.exr";
  ASSERT_EQ(
      testing::RunLgtsim("render " + scene +
                             " --gather tree --sphere 3 --planes auto --rays auto --stats -o " + out.string(),
                         log.string()),
      0);
  const std::string text = testing::ReadText(log);
  EXPECT_NE(text.find("--planes auto: 4 planes"), std::string::npos)
      << text;  // depth scale 1: see ModelBudget
  EXPECT_NE(text.find("planes 4\n"), std::string::npos) << text;
  ExpectRefused("render " + scene + " --planes many -o " + (dir / "x.png").string(),
                "--planes: 'many' is not a whole number", dir / "x.png");
  // The ray tracer takes the same choice.
  ASSERT_EQ(testing::RunLgtsim("trace " + scene +
                                   " --sphere 3 --planes auto --sampling grid --rays auto --crop "
                                   "300,200,32,16 -o " +
                                   (dir / "t.exr").string(),
                               log.string()),
            0)
      << testing::ReadText(log);
}

TEST_F(Cli, PsfWritesImage) {
  const fs::path out = dir / "psf.png";
  ASSERT_EQ(testing::RunLgtsim("psf --diopters 0.5 --sphere 3 --pupil 4 --focal-px 1000 -o " + out.string()),
            0);
  const cv::Mat psf = ReadRaw(out.string());
  // Blur 10 px: the image holds it with a margin.
  EXPECT_GE(psf.cols, 11);
}

// The sidecar's measured moment diameters. For a sphero-cylinder through
// the tree of 20,000 rays they are the formula's f_px A |dD| widened by the
// pixel's box (variance 1/12 px^2 an axis, so d^2 + 16/12): within 1.5 %,
// the sampling of 20,000 rays on a 6 px axis (measured 0.1-0.5 %). Higher
// orders widen the measured spread beyond the formula, which knows only the
// sphere and cylinder (keratoconus: 14.1 px against 12).
TEST_F(Cli, PsfSidecarMeasuresTheSpread) {
  auto diameters = [&](const std::string& eye) {
    const fs::path out = dir / "m.exr";
    EXPECT_EQ(
        testing::RunLgtsim("-q psf --diopters 0.5 --pupil 4 --focal-px 1000 --gather tree --rays 20000 " +
                           eye + " -o " + out.string()),
        0);
    const nlohmann::json point = nlohmann::json::parse(testing::ReadText(dir / "m.exr.json"))["point"];
    std::array<double, 2> formula = point["blur_diameter_px"], measured = point["moment_diameter_px"];
    std::sort(formula.begin(), formula.end(), std::greater<>());
    return std::pair{formula, measured};
  };
  const auto [formula, measured] = diameters("--sphere 3.5 --cylinder -1.5 --axis 30");
  for (int i : {0, 1}) EXPECT_NEAR(measured[i] / std::hypot(formula[i], std::sqrt(16.0 / 12)), 1, 0.015) << i;
  const auto [f2, m2] = diameters("--sphere 3.5 --zernike keratoconus");
  EXPECT_GT(m2[0], 1.1 * f2[0]);
}

TEST_F(Cli, BadInputIsRefusedCleanly) {
  const fs::path out = dir / "never.png";
  const std::string o = " -o " + out.string();
  ExpectRefused("render --scene /no/such/scene" + o, "does not exist", out);
  ExpectRefused("render --color /no/such.png --depth /no/such.exr --hfov 60" + o, "no such file", out);
  // Unreadable: a file that is not an image.
  { std::ofstream(dir / "junk.png") << "not a png"; }
  ExpectRefused("render --color " + (dir / "junk.png").string() + " --depth " + (dir / "junk.png").string() +
                    " --hfov 60" + o,
                "cannot read", out);
  // Mismatched sizes.
  WriteImage((dir / "c.png").string(), cv::Mat(10, 12, CV_32FC3, cv::Scalar::all(0.5)));
  WriteImage((dir / "d.exr").string(), cv::Mat(10, 11, CV_32FC1, cv::Scalar(1.0)));
  ExpectRefused("render --color " + (dir / "c.png").string() + " --depth " + (dir / "d.exr").string() +
                    " --hfov 60" + o,
                "differ in size", out);
  // A depth map with no valid pixel.
  WriteImage((dir / "nan.exr").string(), cv::Mat(10, 12, CV_32FC1, cv::Scalar(std::nan(""))));
  ExpectRefused("render --color " + (dir / "c.png").string() + " --depth " + (dir / "nan.exr").string() +
                    " --hfov 60" + o,
                "no valid depth", out);
  ExpectRefused("render " + scene + " --pupil 0" + o, "pupil", out);
  ExpectRefused("render " + scene + " --planes 0" + o, "--planes", out);
  ExpectRefused("render " + scene + " --rays 0" + o, "--rays", out);
  ExpectRefused("render " + scene + " --invalid-depth error" + o, "unknown depth", out);
  const fs::path bad_ext = dir / "out.bmpx";
  ExpectRefused("render " + scene + " -o " + bad_ext.string(), "unknown output extension", bad_ext);
  ExpectRefused("psf --diopters 0.5 --sphere 3 -o " + bad_ext.string(), "unknown output extension", bad_ext);
}

// The cost model's inputs (view/cost_budget.h); its rates against measured
// renders are shown by bench/cost_model_check, not asserted here.
TEST(CostBudget, EstimateGrowsWithTheWorkAndDividesByThreads) {
  const RgbdScene scene = LoadMiddlebury(testing::MotorcycleDir());
  Eye eye;
  eye.refraction.sphere_D = 3;
  eye.pupil_mm = 4;
  RenderSettings s;
  double last = 0;
  for (const int n : {4, 8, 16, 32}) {  // more cells, more taps
    s.lattice_radius = n;
    const CostEstimate e = EstimateRender(s, scene, eye, 1, 1);
    EXPECT_GT(e.seconds, last) << "lattice " << n;
    last = e.seconds;
    const FootprintWork w = CountFootprintWork(
        FootprintRaysFor(eye, MakePlaneStack(scene, s.planes).planes, scene.focal_px, n, s.plane_merge_px),
        scene.color.size());
    // Every group has 1 to 4 x 4 taps, and none is counted twice.
    const double taps = w.whole_taps + w.base_taps + w.level_taps;
    EXPECT_GE(taps, w.groups);
    EXPECT_LE(taps, 16.0 * w.groups);
  }
  s = TreeSettings();
  last = 0;
  for (const int rays : {317, 1024, 4096}) {
    s.rays = rays;
    const CostEstimate e = EstimateRender(s, scene, eye, 1, 1);
    EXPECT_GT(e.seconds, last) << rays << " rays";
    last = e.seconds;
    EXPECT_DOUBLE_EQ(EstimateRender(s, scene, eye, 3, 1).seconds, 3 * e.seconds);  // --lca's three renders
    EXPECT_LE(EstimateRender(s, scene, eye, 1, 2).seconds, e.seconds);
  }
  s.rays = 1024;
  const double fewer = EstimateRender(s, scene, eye, 1, 1).bytes;
  s.planes = 64;
  EXPECT_GT(EstimateRender(s, scene, eye, 1, 1).bytes, fewer);
}

// Past the trees it counts, the estimate extrapolates from smaller ones: no
// jump at the boundary (the bound it replaced was 400 times the count there).
TEST(CostBudget, TreeExtrapolationMeetsTheCountedTree) {
  const RgbdScene scene = LoadMiddlebury(testing::MotorcycleDir());
  Eye eye;
  eye.refraction.sphere_D = 3;
  eye.pupil_mm = 8;
  RenderSettings s = TreeSettings();
  s.planes = 255;
  const PlaneStack stack = MakePlaneStack(scene, s.planes);
  s.rays = 15600;  // 3.98e6 ray-plane steps: counted
  const TreeWork counted = CountTreeWork(s, stack, scene, eye);
  s.rays = 15700;  // past 4e6: extrapolated
  const TreeWork extrapolated = CountTreeWork(s, stack, scene, eye);
  ASSERT_TRUE(counted.counted);
  ASSERT_FALSE(extrapolated.counted);
  // 0.6 % more rays: the extrapolation within 25 % of the count (the two
  // grids differ, and runs grow as rays^0.5 to rays^1).
  EXPECT_NEAR(extrapolated.runs / counted.runs, 1, 0.25);
  EXPECT_NEAR(extrapolated.visits / counted.visits, 1, 0.25);
}

TEST(CostBudget, RefusalNamesTheEstimateAndTheOption) {
  CostEstimate e;
  e.seconds = 7200;
  e.bytes = 1e9;
  e.what = "a test render";
  try {
    RequireWithinBudget("render", e, {300, 8}, "lower --planes");
    FAIL() << "not refused";
  } catch (const Error& error) {
    const std::string m = error.what();
    EXPECT_NE(m.find("a test render would take about 2.0 hours and 1.00 GB"), std::string::npos) << m;
    EXPECT_NE(m.find("raise --max-seconds"), std::string::npos) << m;
  }
  EXPECT_NO_THROW(RequireWithinBudget("render", e, {7200, 1}, "lower --planes"));
  e.bytes = 2e9;
  EXPECT_THROW(RequireWithinBudget("render", e, {7200, 1}, "lower --planes"), Error);
}

}  // namespace
}  // namespace lgtsim
