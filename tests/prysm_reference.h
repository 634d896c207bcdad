// prysm's wave-optics PSFs (tests/python/prysm_psf.py) for the C++ tests:
// the independent reference of hoa_test and diffraction_test.
#pragma once
#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include <cstdlib>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "test_util.h"

namespace lgtsim::testing {

inline std::string Python() {
  const char* env = std::getenv("LGTSIM_PYTHON");
  return env && *env ? env : "python3";
}

struct PsfCase {
  std::string name;
  double pupil_mm;
  double defocus_D;  // P - D
  double zernike_pupil_mm;
  std::map<int, double> display_um;
};

// prysm's PSFs for the cases, each `size` px, through one Python process;
// `sub` x `sub` samples per pixel (15 for sharp caustics, 7 for defocus).
inline std::vector<cv::Mat> PrysmPsfs(const std::vector<PsfCase>& cases, const std::vector<int>& sizes,
                                      double focal_px, double wavelength_nm, int sub = 15) {
  const std::filesystem::path dir = TempDir("prysm");
  std::string cmd = Python() + " " + LGTSIM_TESTS_DIR + "/python/prysm_psf.py";
  for (size_t i = 0; i < cases.size(); ++i) {
    std::ostringstream spec;
    spec.precision(17);
    spec << "{\"output\": \"" << (dir / (std::to_string(i) + ".f64")).string() << "\", \"size\": " << sizes[i]
         << ", \"pupil_mm\": " << cases[i].pupil_mm << ", \"wavelength_nm\": " << wavelength_nm
         << ", \"focal_px\": " << focal_px << ", \"sub\": " << sub
         << ", \"defocus_D\": " << cases[i].defocus_D
         << ", \"zernike_pupil_mm\": " << cases[i].zernike_pupil_mm << ", \"zernike_um\": {";
    bool first = true;
    for (const auto& [j, c] : cases[i].display_um) {
      spec << (first ? "" : ", ") << "\"" << j << "\": " << c;
      first = false;
    }
    spec << "}}";
    const std::filesystem::path p = dir / (std::to_string(i) + ".json");
    std::ofstream(p) << spec.str();
    cmd += " " + p.string();
  }
  const int rc = std::system((cmd + " > " + (dir / "log.txt").string() + " 2>&1").c_str());
  EXPECT_EQ(rc, 0) << "prysm failed (scripts/install-deps.sh installs it): " << ReadText(dir / "log.txt");
  std::vector<cv::Mat> out;
  for (size_t i = 0; i < cases.size(); ++i) {
    cv::Mat m(sizes[i], sizes[i], CV_64FC1, cv::Scalar(0));
    std::ifstream in(dir / (std::to_string(i) + ".f64"), std::ios::binary);
    in.read(reinterpret_cast<char*>(m.data), std::streamsize(m.total() * sizeof(double)));
    EXPECT_TRUE(in.good()) << cases[i].name;
    cv::Mat f;
    m.convertTo(f, CV_32F);
    out.push_back(f);
  }
  std::filesystem::remove_all(dir);
  return out;
}

}  // namespace lgtsim::testing
