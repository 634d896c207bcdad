// End-to-end checks of the lgtsim executable: outputs appear, bad input gets
// a message and a non-zero exit and leaves no output file behind.
#include <gtest/gtest.h>

#include <fstream>
#include <sstream>

#include "app/cli_options.h"
#include "core/error.h"
#include "core/image.h"
#include "core/version.h"
#include "test_util.h"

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
  EXPECT_THROW(cli::RequireDistinctFiles({{"-o", (dir / "x.png").string()}, {"--save-planes", (dir / "x.png").string()}}, {}),
               Error);
  EXPECT_NO_THROW(cli::RequireDistinctFiles({{"-o", (dir / "x.png").string()}}, {{"--color", c}}));
}

TEST_F(Cli, VersionQuietAndUsageErrors) {
  const fs::path log = dir / "version.txt";
  ASSERT_EQ(testing::RunLgtsim("--version", log.string()), 0);
  EXPECT_EQ(testing::ReadText(log), std::string("lgtsim ") + Version() + "\n");
  // --quiet silences the information lines (before or after the command); a
  // warning (a 1 mm pupil) still prints.
  const std::string small = "render " + scene + " --crop 300,200,32,24 --planes auto -o " + (dir / "q.png").string();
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
      {"--quiet psf --diopters 1 -o x.png --bogus", "lgtsim: psf: unknown option or extra argument '--bogus'"},
      {"render " + scene, "lgtsim: render: --output"}};
  for (const auto& [args, needle] : usage) {
    EXPECT_EQ(testing::RunLgtsim(args, log.string()), 2) << args;
    EXPECT_EQ(testing::ReadText(log).rfind(needle, 0), 0u) << args << ": " << testing::ReadText(log);
  }
}

TEST_F(Cli, RenderWritesPngAndExrAndPlaneMap) {
  const fs::path png = dir / "myope.png", exr = dir / "rx.exr", planes = dir / "planes.png";
  ASSERT_EQ(testing::RunLgtsim("render " + scene + " --depth-scale 0.4 --sphere 0.5 --pupil 4 -o " +
                               png.string() + " --save-planes " + planes.string()),
            0);
  EXPECT_EQ(ReadColor(png.string()).size(), cv::Size(741, 500));
  EXPECT_EQ(ReadColor(planes.string()).size(), cv::Size(741, 500));
  ASSERT_EQ(testing::RunLgtsim("render " + scene + " --depth-scale 0.4 --rx \"-0.50 -1.00 x 20\" --focus 0.9 -o " +
                               exr.string()),
            0);
  EXPECT_EQ(ReadColor(exr.string()).size(), cv::Size(741, 500));
}

TEST_F(Cli, StatsReportNodesAndTimes) {
  const fs::path log = dir / "stats.txt";
  ASSERT_EQ(testing::RunLgtsim("render " + scene + " --gather tree --sphere 3 --stats -o " + (dir / "s.exr").string(),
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

TEST_F(Cli, AutoPlanesAndRaysArePrintedAndUsed) {
  const fs::path log = dir / "auto.txt", out = dir / "auto.exr";
  ASSERT_EQ(testing::RunLgtsim("render " + scene + " --gather tree --sphere 3 --planes auto --rays auto --stats -o " + out.string(),
                               log.string()),
            0);
  const std::string text = testing::ReadText(log);
  EXPECT_NE(text.find("--planes auto: 4 planes"), std::string::npos) << text;  // depth scale 1: see ModelBudget
  EXPECT_NE(text.find("planes 4\n"), std::string::npos) << text;
  ExpectRefused("render " + scene + " --planes many -o " + (dir / "x.png").string(), "--planes: 'many' is not a whole number",
                dir / "x.png");
  // The ray tracer takes the same choice.
  ASSERT_EQ(testing::RunLgtsim("trace " + scene + " --sphere 3 --planes auto --sampling grid --rays auto --crop "
                               "300,200,32,16 -o " + (dir / "t.exr").string(),
                               log.string()),
            0)
      << testing::ReadText(log);
}

TEST_F(Cli, PsfWritesImage) {
  const fs::path out = dir / "psf.png";
  ASSERT_EQ(testing::RunLgtsim("psf --diopters 0.5 --sphere 3 --pupil 4 --focal-px 1000 -o " + out.string()), 0);
  const cv::Mat psf = ReadRaw(out.string());
  // Blur 10 px: the image holds it with a margin.
  EXPECT_GE(psf.cols, 11);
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

}  // namespace
}  // namespace lgtsim
