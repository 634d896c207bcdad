#include "validate/corrections.h"

#include <limits>

#include <algorithm>
#include <cmath>

#include "core/error.h"
#include "core/image.h"

namespace lgtsim {

namespace {

nlohmann::json AffineJson(const cv::Matx23d& g) {
  return {{g(0, 0), g(0, 1), g(0, 2)}, {g(1, 0), g(1, 1), g(1, 2)}};
}

cv::Matx23d AffineFromJson(const nlohmann::json& g, const std::string& what) {
  Require(g.is_array() && g.size() == 2 && g[0].size() == 3 && g[1].size() == 3,
          "corrections: " + what + " must be a 2x3 matrix");
  cv::Matx23d a;
  for (int r = 0; r < 2; ++r)
    for (int k = 0; k < 3; ++k) a(r, k) = g[r][k].get<double>();
  return a;
}

}  // namespace

nlohmann::json CorrectionsToJson(const Corrections& c) {
  nlohmann::json j = {{"source", c.source},
                      {"geometry", AffineJson(c.geometry)},
                      {"gain", c.gain},
                      {"axis_deg", c.axis_deg},
                      {"power_axis_D", c.power_axis_D},
                      {"power_across_D", c.power_across_D},
                      {"nominal_axis_D", c.nominal_axis_D},
                      {"nominal_across_D", c.nominal_across_D}};
  if (c.lateral_colour)
    j["channel_geometry"] = {AffineJson(c.channel_geometry[0]), AffineJson(c.channel_geometry[1]),
                             AffineJson(c.channel_geometry[2])};
  return j;
}

Corrections CorrectionsFromJson(const nlohmann::json& whole) {
  // `lgtsim calibrate`'s output holds them under "corrections".
  const nlohmann::json& j = whole.contains("corrections") ? whole.at("corrections") : whole;
  try {
    Corrections c;
    c.source = j.value("source", std::string("calibration"));
    c.geometry = AffineFromJson(j.at("geometry"), "geometry");
    c.channel_geometry = {c.geometry, c.geometry, c.geometry};
    if (j.contains("channel_geometry")) {
      const auto& cg = j.at("channel_geometry");
      Require(cg.is_array() && cg.size() == 3,
              "corrections: channel_geometry must hold three 2x3 matrices (R, G, B)");
      c.lateral_colour = true;
      for (int ch = 0; ch < 3; ++ch) c.channel_geometry[ch] = AffineFromJson(cg[ch], "channel_geometry");
    }
    c.gain = j.at("gain").get<std::array<double, 3>>();
    c.axis_deg = j.at("axis_deg").get<double>();
    c.power_axis_D = j.at("power_axis_D").get<std::array<double, 3>>();
    c.power_across_D = j.at("power_across_D").get<std::array<double, 3>>();
    c.nominal_axis_D = j.at("nominal_axis_D").get<double>();
    c.nominal_across_D = j.at("nominal_across_D").get<double>();
    return c;
  } catch (const nlohmann::json::exception& e) {
    throw Error(std::string("corrections: ") + e.what());
  }
}

std::array<double, 3> WhitePatchGain(const ChartLayout& layout, const cv::Matx23d& g,
                                     const cv::Mat& reference8, const cv::Mat& capture8) {
  Require(reference8.size() == capture8.size(), "white patches: reference and capture differ in size");
  const cv::Mat ref = DecodeEightBit(reference8), cap = DecodeEightBit(capture8);
  const cv::Rect image(0, 0, ref.cols, ref.rows);
  cv::Scalar sum_ref, sum_cap;
  int used = 0;
  for (const WhitePatch& p : layout.white_patches) {
    // The central half of the patch: clear of the blur of any ink around it.
    const cv::Rect r(p.x + p.w / 4, p.y + p.h / 4, std::max(1, p.w / 2), std::max(1, p.h / 2));
    const double cx = r.x + (r.width - 1) / 2.0, cy = r.y + (r.height - 1) / 2.0;
    const double mx = g(0, 0) * cx + g(0, 1) * cy + g(0, 2), my = g(1, 0) * cx + g(1, 1) * cy + g(1, 2);
    const cv::Rect m(static_cast<int>(std::lround(mx - (r.width - 1) / 2.0)),
                     static_cast<int>(std::lround(my - (r.height - 1) / 2.0)), r.width, r.height);
    if ((r & image) != r || (m & image) != m) continue;
    sum_ref += cv::mean(ref(r));
    sum_cap += cv::mean(cap(m));
    ++used;
  }
  Require(used > 0, "white patches: none lies inside both the reference and the capture");
  std::array<double, 3> gain{};
  for (int c = 0; c < 3; ++c) {
    Require(sum_ref[c] > 0, "white patches: the reference's patches are black");
    gain[c] = sum_cap[c] / sum_ref[c];
  }
  return gain;
}

Corrections NominalCorrections(const TrialLens& lens, const ChartLayout& layout, const cv::Mat& reference8,
                               const cv::Mat& capture8) {
  // The chart's distance in the magnification (core/spectacle_lens.h), as the capture has it.
  const double distance = layout.distance_m > 0 ? layout.distance_m : std::numeric_limits<double>::infinity();
  const LensOptics chromatic = LensOpticsFor(lens, true, distance);
  Corrections c;
  c.geometry = MagnificationMap(chromatic.mag_axis, chromatic.mag_across, lens.axis_deg, reference8.size());
  c.lateral_colour = true;
  for (int ch = 0; ch < 3; ++ch)
    c.channel_geometry[ch] = MagnificationMap(chromatic.mag_axis_c[ch], chromatic.mag_across_c[ch],
                                              lens.axis_deg, reference8.size());
  c.axis_deg = lens.axis_deg;
  c.power_axis_D = chromatic.power_axis_D;
  c.power_across_D = chromatic.power_across_D;
  c.nominal_axis_D = chromatic.nominal_axis_D;
  c.nominal_across_D = chromatic.nominal_across_D;
  c.gain = WhitePatchGain(layout, c.geometry, reference8, capture8);
  return c;
}

}  // namespace lgtsim
