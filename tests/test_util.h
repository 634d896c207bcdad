// Helpers shared by the tests: the Middlebury scene's path, synthetic
// scenes, image comparison and running the lgtsim executable.
#pragma once
#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

namespace lgtsim::testing {

// The Motorcycle scene (CMake's LGTSIM_SCENE_DIR: the shared copy, or the
// fetched data/motorcycle).
inline std::string MotorcycleDir() { return LGTSIM_SCENE_DIR; }

inline double MaxAbsDiff(const cv::Mat& a, const cv::Mat& b) { return cv::norm(a, b, cv::NORM_INF); }

// Runs `lgtsim ARGS` through the shell; returns the exit status.
inline int RunLgtsim(const std::string& args, const std::string& log = "/dev/null") {
  const std::string cmd = std::string(LGTSIM_BINARY) + " " + args + " >" + log + " 2>&1";
  const int rc = std::system(cmd.c_str());
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

inline std::filesystem::path TempDir(const std::string& name) {
  auto p =
      std::filesystem::temp_directory_path() / ("lgtsim_test_" + name + "_" + std::to_string(::getpid()));
  std::filesystem::create_directories(p);
  return p;
}

inline std::string ReadText(const std::filesystem::path& p) {
  std::ifstream in(p);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// Runs `lgtsim ARGS` expecting a refusal: a non-zero exit, `needle` in the
// message, and none of `outputs` left behind. The message goes to `log`.
inline void ExpectRefused(const std::string& args, const std::string& needle,
                          const std::vector<std::filesystem::path>& outputs,
                          const std::filesystem::path& log) {
  EXPECT_NE(RunLgtsim(args, log.string()), 0) << args;
  const std::string msg = ReadText(log);
  EXPECT_NE(msg.find(needle), std::string::npos) << "message was: " << msg;
  for (const auto& out : outputs) EXPECT_FALSE(std::filesystem::exists(out)) << out;
}

}  // namespace lgtsim::testing
