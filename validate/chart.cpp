#include "validate/chart.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <numbers>

#include <opencv2/imgproc.hpp>

#include "core/error.h"
#include "core/pupil.h"
#include "core/text_io.h"

namespace lgtsim {
namespace {

constexpr int kShift = 8;  // fractional bits of the polygon and circle coordinates

// A chart coordinate (pixel centres at integers) on the supersampled canvas, fixed point.
cv::Point ToCanvas(double x, double y, int s) {
  const double f = 1 << kShift;
  return {static_cast<int>(std::lround((s * (x + 0.5) - 0.5) * f)),
          static_cast<int>(std::lround((s * (y + 0.5) - 0.5) * f))};
}

// One tumbling E: three arms and a spine, each a fifth of the letter high, the
// open side pointing at `orientation_deg` (counter-clockwise on screen).
void DrawE(cv::Mat& canvas, const Optotype& e, int s) {
  const double u = e.size_px / 5;
  const double a = e.orientation_deg * std::numbers::pi / 180;
  const double c = std::cos(a), sn = std::sin(a);
  // Rectangles in the letter's frame (x right, y up), open side towards +x.
  const double rects[4][4] = {{-2.5, -1.5, -2.5, 2.5},   // spine
                              {-2.5, 2.5, 1.5, 2.5},     // top arm
                              {-2.5, 2.5, -0.5, 0.5},    // middle arm
                              {-2.5, 2.5, -2.5, -1.5}};  // bottom arm
  for (const auto& r : rects) {
    std::vector<cv::Point> poly;
    const double xs[4] = {r[0], r[1], r[1], r[0]}, ys[4] = {r[2], r[2], r[3], r[3]};
    for (int k = 0; k < 4; ++k) {
      const double lx = xs[k] * u, ly = ys[k] * u;
      const double dx = c * lx - sn * ly, dy_up = sn * lx + c * ly;
      poly.push_back(ToCanvas(e.x + dx, e.y - dy_up, s));
    }
    cv::fillConvexPoly(canvas, poly, cv::Scalar(1.0), cv::LINE_8, kShift);
  }
}

}  // namespace

double OptotypeSizePx(double logmar, double focal_px) {
  return focal_px * 5.0 * std::pow(10.0, logmar) * std::numbers::pi / 10800.0;
}

Chart DrawChart(const ChartOptions& o) {
  Require(o.width >= 64 && o.height >= 64 && o.width <= 20000 && o.height <= 20000,
          "chart size must be between 64 and 20000 pixels a side");
  Require(std::isfinite(o.distance_m) && o.distance_m > 0, "chart distance must be > 0 m");
  Require(std::isfinite(o.focal_px) && o.focal_px > 0, "chart focal length must be > 0 px");
  Require(o.letters_per_row >= 1, "a chart row needs at least one letter");
  Require(o.logmar_step > 0 && o.logmar_max >= o.logmar_min,
          "logMAR range must be increasing with a step > 0");
  Require(o.supersample >= 1 && o.supersample <= 16, "supersampling must be 1..16");
  Require(
      o.fiducials_per_row >= 2 && o.fiducials_per_side >= 0 && o.fiducial_radius_px >= 0,
      "a chart needs at least 2 fiducials per row, none or more per side, and a radius >= 0 (0: automatic)");
  Require(o.ink >= 0 && o.ink < o.white && o.white <= 1,
          "chart reflectances must satisfy 0 <= ink < white <= 1");
  ChartLayout L;
  L.width = o.width;
  L.height = o.height;
  L.distance_m = o.distance_m;
  L.focal_px = o.focal_px;
  L.white = o.white;
  L.ink = o.ink;
  const double cx = (o.width - 1) / 2.0, cy = (o.height - 1) / 2.0, hw = o.width / 2.0, hh = o.height / 2.0;
  const double short_side = std::min(o.width, o.height);
  // Ink keeps this far from every white patch, so a blur of up to ~2 margins in
  // diameter leaves each patch's centre white.
  L.margin_px = static_cast<int>(std::lround(0.06 * short_side));

  // Fiducials: a ring over the field at 80 % / 75 % of the half-sizes, inside
  // what a 14 % magnification still keeps in view: `fiducials_per_row` along
  // the top and the bottom, `fiducials_per_side` between them on the left and
  // the right. Their number and size are what make a lens's dispersion
  // measurable through JPEG (docs/validation.md, "Dispersion recovery"): a dot
  // blurred by a pillbox wider than itself keeps only (r_dot / r_blur)^2 of
  // its contrast, and its colour fringes then fall below the codec's chroma
  // quantisation step.
  const double rf =
      o.fiducial_radius_px > 0 ? o.fiducial_radius_px : std::max(3.0, std::round(0.023 * short_side));
  const double row_spacing = 1.6 * hw / (o.fiducials_per_row - 1),
               side_spacing = 1.5 * hh / (o.fiducials_per_side + 1);
  Require(4 * rf < std::min(row_spacing, side_spacing),
          "fiducials of radius " + std::to_string(rf) +
              " px would crowd each other: fewer or smaller ones, or a larger chart");
  for (int i = 0; i < o.fiducials_per_row; ++i)
    for (double fy : {-0.75, 0.75})
      L.fiducials.push_back({cx - 0.8 * hw + i * row_spacing, cy + fy * hh, rf});
  for (int j = 1; j <= o.fiducials_per_side; ++j)
    for (double fx : {-0.8, 0.8})
      L.fiducials.push_back({cx + fx * hw, cy - 0.75 * hh + j * side_spacing, rf});

  // White patches: four, left and right of the letters.
  const int pw = static_cast<int>(std::lround(0.12 * hw)), ph = pw;
  for (double fx : {-0.62, 0.62})
    for (double fy : {-0.3, 0.3})
      L.white_patches.push_back({static_cast<int>(std::lround(cx + fx * hw - pw / 2.0)),
                                 static_cast<int>(std::lround(cy + fy * hh - ph / 2.0)), pw, ph});

  // Letters: rows from the smallest logMAR up while they fit between the
  // patches' margins and the fiducial ring.
  const double area_half_w = 0.62 * hw - pw / 2.0 - L.margin_px;
  double area_h = 2 * (0.75 * hh - rf) - 2 * rf - 8;
  // The step wedge: a strip of steps at 43-55 % of the half-height below the
  // centre, 50 % of the half-width either side; the letters kept within 33 %
  // (clear of the paper bands the calibration reads above the steps), the
  // bottom dots a blurred dot's window away below.
  if (o.step_wedge) {
    area_h = std::min(area_h, 0.66 * hh);
    const int n = static_cast<int>(std::size(kStepWedgeReflectance));
    const double x0 = cx - 0.5 * hw, step_w = hw / n;
    for (int i = 0; i < n; ++i) {  // abutting, whole pixels
      const int xa = static_cast<int>(std::lround(x0 + i * step_w)),
                xb = static_cast<int>(std::lround(x0 + (i + 1) * step_w));
      L.grey_steps.push_back({xa, static_cast<int>(std::lround(cy + 0.43 * hh)), xb - xa,
                              static_cast<int>(std::lround(0.12 * hh)), kStepWedgeReflectance[i]});
    }
  }
  std::vector<double> rows;  // logMAR, smallest first
  double used = 0;
  for (int k = 0;; ++k) {
    const double v = o.logmar_min + k * o.logmar_step;
    if (v > o.logmar_max + 1e-9) break;
    const double size = OptotypeSizePx(v, o.focal_px);
    const double need = size + (rows.empty() ? 0 : OptotypeSizePx(rows.back(), o.focal_px));
    if (used + need > area_h || (2 * o.letters_per_row - 1) * size > 2 * area_half_w) break;
    used += need;
    rows.push_back(v);
  }
  Require(!rows.empty(), "the chart has no room for a row of logMAR " + std::to_string(o.logmar_min) +
                             " letters at " + std::to_string(o.focal_px) +
                             " px focal length; make it larger");
  double y = cy - used / 2;
  int index = 0;
  for (int i = static_cast<int>(rows.size()) - 1; i >= 0; --i) {
    const double size = OptotypeSizePx(rows[i], o.focal_px);
    const double yc = y + size / 2;
    for (int j = 0; j < o.letters_per_row; ++j) {
      const double xc = cx + (2 * j - (o.letters_per_row - 1)) * size;
      const int orientation = 90 * static_cast<int>(Hash64(o.seed * 0x9E3779B97F4A7C15ull + index++) % 4);
      L.optotypes.push_back({std::round(rows[i] * 1000) / 1000, xc, yc, size, orientation});
    }
    y += size + (i > 0 ? OptotypeSizePx(rows[i - 1], o.focal_px) : 0);
  }

  // Draw ink coverage at `supersample` x, area-average down, map to reflectance.
  const int s = o.supersample;
  cv::Mat canvas = cv::Mat::zeros(o.height * s, o.width * s, CV_32FC1);
  for (const Optotype& e : L.optotypes) DrawE(canvas, e, s);
  for (const Fiducial& f : L.fiducials)
    cv::circle(canvas, ToCanvas(f.x, f.y, s), static_cast<int>(std::lround(f.radius_px * s * (1 << kShift))),
               cv::Scalar(1.0), cv::FILLED, cv::LINE_8, kShift);
  cv::Mat coverage;
  cv::resize(canvas, coverage, cv::Size(o.width, o.height), 0, 0, cv::INTER_AREA);
  cv::Mat grey = o.white - (o.white - o.ink) * coverage;
  for (const GreyStep& g : L.grey_steps)  // whole pixels: no edge to area-average
    grey(cv::Rect(g.x, g.y, g.w, g.h)).setTo(o.white * g.reflectance);
  Chart chart;
  cv::merge(std::vector<cv::Mat>{grey, grey, grey}, chart.image);
  chart.layout = L;
  return chart;
}

nlohmann::json ChartLayoutToJson(const ChartLayout& L) {
  nlohmann::json j;
  j["width"] = L.width;
  j["height"] = L.height;
  j["distance_m"] = L.distance_m;
  j["focal_px"] = L.focal_px;
  j["pixel_pitch_m"] = L.distance_m / L.focal_px;
  j["white"] = L.white;
  j["ink"] = L.ink;
  j["margin_px"] = L.margin_px;
  j["fiducials"] = nlohmann::json::array();
  for (const Fiducial& f : L.fiducials)
    j["fiducials"].push_back({{"x", f.x}, {"y", f.y}, {"radius_px", f.radius_px}});
  j["white_patches"] = nlohmann::json::array();
  for (const WhitePatch& p : L.white_patches)
    j["white_patches"].push_back({{"x", p.x}, {"y", p.y}, {"w", p.w}, {"h", p.h}});
  if (!L.grey_steps.empty()) {
    j["grey_steps"] = nlohmann::json::array();
    for (const GreyStep& g : L.grey_steps)
      j["grey_steps"].push_back(
          {{"x", g.x}, {"y", g.y}, {"w", g.w}, {"h", g.h}, {"reflectance", g.reflectance}});
  }
  j["optotypes"] = nlohmann::json::array();
  for (const Optotype& e : L.optotypes)
    j["optotypes"].push_back({{"logmar", e.logmar},
                              {"x", e.x},
                              {"y", e.y},
                              {"size_px", e.size_px},
                              {"orientation_deg", e.orientation_deg}});
  return j;
}

ChartLayout ChartLayoutFromJson(const nlohmann::json& j) {
  try {
    ChartLayout L;
    L.width = j.at("width").get<int>();
    L.height = j.at("height").get<int>();
    L.distance_m = j.at("distance_m").get<double>();
    L.focal_px = j.at("focal_px").get<double>();
    L.white = j.value("white", 1.0);
    L.ink = j.value("ink", 0.0);
    L.margin_px = j.value("margin_px", 0);
    for (const auto& f : j.at("fiducials"))
      L.fiducials.push_back(
          {f.at("x").get<double>(), f.at("y").get<double>(), f.at("radius_px").get<double>()});
    // White patches and optotypes may be absent (a photographed chart's layout
    // needs only its fiducials); entries that are there must be complete.
    for (const auto& p : j.value("white_patches", nlohmann::json::array()))
      L.white_patches.push_back(
          {p.at("x").get<int>(), p.at("y").get<int>(), p.at("w").get<int>(), p.at("h").get<int>()});
    for (const auto& g : j.value("grey_steps", nlohmann::json::array())) {
      L.grey_steps.push_back({g.at("x").get<int>(), g.at("y").get<int>(), g.at("w").get<int>(),
                              g.at("h").get<int>(), g.at("reflectance").get<double>()});
      Require(L.grey_steps.back().reflectance > 0 && L.grey_steps.back().reflectance <= 1 &&
                  L.grey_steps.back().w > 0 && L.grey_steps.back().h > 0,
              "chart layout: a grey step needs a reflectance in (0, 1] and a positive size");
    }
    for (const auto& e : j.value("optotypes", nlohmann::json::array()))
      L.optotypes.push_back({e.at("logmar").get<double>(), e.at("x").get<double>(), e.at("y").get<double>(),
                             e.at("size_px").get<double>(), e.value("orientation_deg", 0)});
    Require(L.width > 0 && L.height > 0 && L.distance_m > 0 && L.focal_px > 0,
            "chart layout: width, height, distance_m and focal_px must be > 0");
    return L;
  } catch (const nlohmann::json::exception& e) {
    throw Error(std::string("chart layout: ") + e.what());
  }
}

void WriteChartLayout(const std::string& path, const ChartLayout& layout) {
  WriteTextFile(path, ChartLayoutToJson(layout).dump(2) + "\n");
}

ChartLayout ReadChartLayout(const std::string& path) {
  try {
    return ChartLayoutFromJson(ReadJsonFile(path));
  } catch (const Error& e) {
    throw Error("'" + path + "': " + e.what(), e.kind() == ErrorKind::kUsage ? ErrorKind::kInput : e.kind());
  }
}

std::string DefaultLayoutPath(const std::string& chart_path) {
  return std::filesystem::path(chart_path).replace_extension(".json").string();
}

}  // namespace lgtsim
