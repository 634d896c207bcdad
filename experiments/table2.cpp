#include "experiments/table2.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <sstream>
#include <tuple>

#include <opencv2/imgproc.hpp>

#include "core/error.h"
#include "core/eye.h"
#include "core/image.h"
#include "core/pupil.h"
#include "core/scene.h"
#include "core/timer.h"
#include "lgt/render.h"

namespace lgtsim {

const std::vector<PaperRow>& PaperTable2() {
  static const std::vector<PaperRow> rows = {
      {1, 0, -1, 86, 0.959, 34.426, 0.959, 34.401},        {2, 0, -0.5, 82, 0.942, 32.434, 0.942, 32.411},
      {3, -0.25, -2.25, 69, 0.952, 36.382, 0.950, 36.312}, {4, 1, 0, 0, 0.986, 42.220, 0.987, 42.370},
      {5, 2.25, 0, 0, 0.991, 43.204, 0.991, 43.078},
  };
  return rows;
}

namespace {

Eye CameraEye(double focus_m, double pupil_mm, double power_axis, double power_across, double axis_deg) {
  Eye e;
  e.pupil_mm = pupil_mm;
  // The camera focused at focus_m is an eye that focuses there (S = 1 / focus);
  // the lens adds its effective power per meridian.
  e.refraction = {1 / focus_m + power_axis, power_across - power_axis, axis_deg};
  return e;
}

}  // namespace

Simulation SimulateCapture(const cv::Mat& reference8, const Corrections& corr, const SimulationSettings& s) {
  Require(reference8.type() == CV_8UC3, "simulation: the reference must be an 8-bit RGB image");
  Require(s.focal_px > 0 && s.distance_m > 0 && s.focus_m > 0 && s.pupil_mm > 0,
          "simulation: focal length, distances and pupil must be > 0");
  Require(corr.axis_deg >= 0 && corr.axis_deg <= 180, "simulation: axis must be in 0..180 degrees");
  const auto t0 = std::chrono::steady_clock::now();
  // 1. The reference in the capture's geometry and brightness (appendix A).
  const cv::Mat reference = DecodeEightBit(reference8);
  auto corrected_scene = [&](const cv::Matx23d& geometry) {
    cv::Mat warped;
    cv::warpAffine(reference, warped, cv::Mat(geometry), reference.size(), cv::INTER_LINEAR,
                   cv::BORDER_REPLICATE);
    warped = warped.mul(cv::Scalar(corr.gain[0], corr.gain[1], corr.gain[2]));
    return MakeScene(warped, cv::Mat(warped.size(), CV_32FC1, cv::Scalar(s.distance_m)), s.focal_px);
  };
  const RgbdScene scene = corrected_scene(corr.geometry);
  // 2. Rays: the paper's 314, or more, so that neighbouring rays land ~1/6 px
  // apart: each cell then gathers ~40 rays and its weight follows the power
  // smoothly (with 314 rays over a 47 px blur the lattice is 2 px coarse, and a
  // 0.03 D chromatic change moves no ray to another cell). The spacing is kept
  // off simple fractions of a pixel (1/6.2): at exactly 1/4 px the rounded
  // cells of 1.057 D and 1.071 D coincide. One plane: the gather's cost is
  // the number of cells, not of rays.
  double max_power = std::max(std::abs(corr.nominal_axis_D), std::abs(corr.nominal_across_D));
  for (int c = 0; c < 3; ++c)
    max_power = std::max({max_power, std::abs(corr.power_axis_D[c]), std::abs(corr.power_across_D[c])});
  const double blur_px =
      s.focal_px * s.pupil_mm * 1e-3 * (max_power + std::abs(1 / s.focus_m - 1 / s.distance_m));
  RenderSettings rs;
  rs.model = GatherModel::kTree;  // Table 2 reproduces the paper: its tree
  rs.planes = 1;
  rs.rays =
      s.rays > 0 ? s.rays : std::max(314, LatticePointsInDisc(static_cast<int>(std::ceil(3.1 * blur_px))));
  // 3. Without chromatic aberration: one tree at the nominal powers.
  Simulation out;
  const RenderResult nca = Render(
      scene, CameraEye(s.focus_m, s.pupil_mm, corr.nominal_axis_D, corr.nominal_across_D, corr.axis_deg), rs);
  out.rays = nca.tree.ray_count;
  out.nca = EncodeEightBit(nca.image);
  // 4. With it: each channel through its own effective powers and, with
  //    lateral colour, from the reference in its own geometry.
  std::vector<cv::Mat> channels(3);
  for (int c = 0; c < 3; ++c) {
    const bool own = corr.lateral_colour && corr.channel_geometry[c] != corr.geometry;
    const RenderResult r = Render(
        own ? corrected_scene(corr.channel_geometry[c]) : scene,
        CameraEye(s.focus_m, s.pupil_mm, corr.power_axis_D[c], corr.power_across_D[c], corr.axis_deg), rs);
    cv::extractChannel(r.image, channels[c], c);
  }
  cv::Mat ca;
  cv::merge(channels, ca);
  out.ca = EncodeEightBit(ca);
  out.render_ms = MsSince(t0);
  return out;
}

namespace {

const PaperRow& FindRow(int row) {
  for (const PaperRow& r : PaperTable2())
    if (r.row == row) return r;
  throw Error("Table 2 has rows 1..5, not " + std::to_string(row));
}

double WrapAxis(double a) {
  a = std::fmod(a, 180.0);
  return a < 0 ? a + 180 : a;
}

// The calibration on one row's images: the chart's layout, the nominal lens
// (its vertex distance starts the alignment), JPEG systematics for JPEG
// inputs. A fit that did not converge is refused.
calibration::LensCalibration FitRow(int row, const TrialLens& lens, const ChartLayout& layout,
                                    const cv::Mat& reference8, const cv::Mat& capture8, bool jpeg,
                                    calibration::CalibrationOptions options) {
  options.layout = layout;
  options.jpeg_systematics = jpeg;
  try {
    calibration::LensCalibration c =
        calibration::CalibrateCapture(DecodeEightBit(reference8), DecodeEightBit(capture8), lens, options);
    Require(c.converged, "calibration did not converge (" + std::to_string(c.warnings.size()) + " warnings" +
                             (c.warnings.empty() ? "" : ": " + c.warnings.back()) + ")");
    return c;
  } catch (const Error& e) {
    throw RowCalibrationError(row, "row " + std::to_string(row) + ": " + e.what());
  }
}

// The rows asked for (all five when none), each checked, photographs only for them.
std::vector<int> RowsToRun(const Table2Options& o) {
  std::vector<int> rows = o.rows;
  if (rows.empty())
    for (const PaperRow& r : PaperTable2()) rows.push_back(r.row);
  for (int r : rows) FindRow(r);
  for (const auto& [r, p] : o.photos) {
    FindRow(r);
    Require(std::find(rows.begin(), rows.end(), r) != rows.end(),
            "photographs given for row " + std::to_string(r) + ", which is not among the rows run");
  }
  Require(o.photos.empty() || o.photo_layout.has_value(),
          "photographs need a chart layout in their pixels (photo_layout) for the white patches and focal "
          "length");
  return rows;
}

// The photographs (reference, capture) per row, read and checked against
// each other and against the layout.
std::map<int, std::pair<cv::Mat, cv::Mat>> ReadPhotographs(const Table2Options& o) {
  std::map<int, std::pair<cv::Mat, cv::Mat>> photos;
  for (const auto& [r, p] : o.photos) {
    const cv::Mat ref = ReadEightBit(p.reference), cap = ReadEightBit(p.capture);
    Require(ref.size() == cap.size(), "row " + std::to_string(r) + ": capture '" + p.capture + "' is " +
                                          std::to_string(cap.cols) + "x" + std::to_string(cap.rows) +
                                          " but reference '" + p.reference + "' is " +
                                          std::to_string(ref.cols) + "x" + std::to_string(ref.rows));
    Require(ref.cols == o.photo_layout->width && ref.rows == o.photo_layout->height,
            "row " + std::to_string(r) + ": the photographs are " + std::to_string(ref.cols) + "x" +
                std::to_string(ref.rows) + " but the layout is " + std::to_string(o.photo_layout->width) +
                "x" + std::to_string(o.photo_layout->height));
    photos[r] = {ref, cap};
  }
  return photos;
}

// What the modelled rows share: the chart, the scene the camera sees (exactly
// what chart.png holds) and the camera (focal length from the chart unless given).
struct ModelledSetup {
  Chart chart;
  cv::Mat scene;
  CameraModel camera;
};

ModelledSetup SetUpModel(const Table2Options& o, bool any_model) {
  ModelledSetup m;
  m.camera = o.camera;
  if (!any_model) return m;
  m.chart = DrawChart(o.chart);
  m.scene = DecodeEightBit(EncodeEightBit(m.chart.image));
  if (m.camera.focal_px <= 0) m.camera.focal_px = m.chart.layout.focal_px;
  return m;
}

// A modelled row's reference (no lens) and capture (through `lens`), with their JPEG bytes and truth.
void CaptureRow(const ModelledSetup& m, const TrialLens& lens, uint64_t seed, Table2Row& t) {
  const uint64_t base = seed * 1000003ull + static_cast<uint64_t>(t.paper.row) * 2;
  CaptureResult ref = CaptureChart(m.scene, m.chart.layout.distance_m, std::nullopt, m.camera, base);
  CaptureResult cap = CaptureChart(m.scene, m.chart.layout.distance_m, lens, m.camera, base + 1);
  t.reference = ref.image;
  t.capture = cap.image;
  t.reference_jpeg = std::move(ref.jpeg);
  t.capture_jpeg = std::move(cap.jpeg);
  t.truth = {{"reference", ref.truth}, {"capture", cap.truth}};
}

// The row's corrections: the nominal ones for what the simulation believes
// about the lens (`assumed`), replaced by a file's or by the calibration's fit.
void CorrectRow(const Table2Options& o, const TrialLens& assumed, const ChartLayout& layout, Table2Row& t) {
  const int row = t.paper.row;
  t.nominal = NominalCorrections(assumed, layout, t.reference, t.capture);
  t.corrections = t.nominal;
  if (auto file = o.corrections.find(row); file != o.corrections.end()) {
    t.corrections = file->second;
    t.corrections_kind = "file";
  } else if (o.calibrate) {
    const bool jpeg =
        t.source == "model" || IsJpegPath(o.photos.at(row).reference) || IsJpegPath(o.photos.at(row).capture);
    t.fit = FitRow(row, assumed, layout, t.reference, t.capture, jpeg, o.calibration);
    t.corrections = t.fit->corrections;
    t.corrections_kind = "fitted";
  }
}

// The tree with the corrections used, scored against the capture; and with
// the nominal ones when those differ.
void SimulateRow(const SimulationSettings& ss, Table2Row& t) {
  t.simulation = SimulateCapture(t.reference, t.corrections, ss);
  t.ca = Compare(t.capture, t.simulation.ca);
  t.nca = Compare(t.capture, t.simulation.nca);
  if (t.corrections_kind == "nominal") {
    t.ca_nominal = t.ca;
    t.nca_nominal = t.nca;
  } else {
    const Simulation nominal = SimulateCapture(t.reference, t.nominal, ss);
    t.ca_nominal = Compare(t.capture, nominal.ca);
    t.nca_nominal = Compare(t.capture, nominal.nca);
  }
}

}  // namespace

std::vector<Table2Row> RunTable2(const Table2Options& o) {
  // Validate everything before the long work.
  const std::vector<int> rows = RowsToRun(o);
  std::map<int, std::pair<cv::Mat, cv::Mat>> photos = ReadPhotographs(o);
  Require(std::isfinite(o.axis_error_deg) && std::isfinite(o.assumed_vertex_m),
          "sweep assumptions must be finite");
  const ModelledSetup model = SetUpModel(o, photos.size() < rows.size());

  std::vector<Table2Row> out;
  for (int row : rows) {
    Table2Row t;
    t.paper = FindRow(row);
    // The paper's axes are marked on the trial frame (ISO 8429, seen facing the camera); the camera
    // looks through the lens from behind, so its view has the mirrored angle (core/eye.h).
    const TrialLens lens{t.paper.sphere_D, t.paper.cylinder_D, DisplayAxisFromClinical(t.paper.axis_deg),
                         o.vertex_m, o.transmission};
    SimulationSettings ss;
    ss.pupil_mm = model.camera.pupil_mm;
    ss.focus_m = model.camera.focus_m;
    ss.rays = o.rays;
    ChartLayout layout;
    if (photos.count(row)) {
      t.source = "photographs";
      std::tie(t.reference, t.capture) = photos[row];
      layout = *o.photo_layout;
      ss.focal_px = o.camera.focal_px > 0 ? o.camera.focal_px : layout.focal_px;
    } else {
      t.source = "model";
      layout = model.chart.layout;
      ss.focal_px = model.camera.focal_px;
      CaptureRow(model, lens, o.seed, t);
    }
    ss.distance_m = layout.distance_m;
    // What the simulation believes about the lens.
    TrialLens assumed = lens;
    if (o.assumed_vertex_m >= 0) assumed.vertex_m = o.assumed_vertex_m;
    assumed.axis_deg = WrapAxis(lens.axis_deg + o.axis_error_deg);
    CorrectRow(o, assumed, layout, t);
    SimulateRow(ss, t);
    out.push_back(std::move(t));
  }
  return out;
}

namespace {

std::string Num(double v, const char* fmt = "%.4f") {
  if (!std::isfinite(v)) return "nan";
  char buf[64];
  std::snprintf(buf, sizeof buf, fmt, v);
  return buf;
}

}  // namespace

std::string Table2Csv(const std::vector<Table2Row>& rows) {
  std::ostringstream s;
  s << "row,S,C,axis,ssim_ca,psnr_ca,ssim_nca,psnr_nca,ssim_ca_nominal,psnr_ca_nominal,ssim_nca_nominal,"
       "psnr_nca_nominal,corrections,v_fit_mm,v_fit_std_mm,gain_r,gain_g,gain_b,mu_r_fit,mu_b_fit\n";
  char buf[512];
  for (const Table2Row& r : rows) {
    constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();  // "nan": not fitted
    const double v = r.fit ? r.fit->vertex_distance_m.value : kNaN,
                 v_std = r.fit ? r.fit->vertex_distance_m.std : kNaN;
    const double mu_r = r.fit ? r.fit->refractive_index[0].value : kNaN;
    const double mu_b = r.fit ? r.fit->refractive_index[2].value : kNaN;
    std::snprintf(buf, sizeof buf, "%d,%g,%g,%g,%.4f,%s,%.4f,%s,%.4f,%s,%.4f,%s,%s,%s,%s,%s,%s,%s,%s,%s\n",
                  r.paper.row, r.paper.sphere_D, r.paper.cylinder_D, r.paper.axis_deg, r.ca.ssim,
                  FormatDecibels(r.ca.psnr, 3).c_str(), r.nca.ssim, FormatDecibels(r.nca.psnr, 3).c_str(),
                  r.ca_nominal.ssim, FormatDecibels(r.ca_nominal.psnr, 3).c_str(), r.nca_nominal.ssim,
                  FormatDecibels(r.nca_nominal.psnr, 3).c_str(), r.corrections_kind.c_str(),
                  Num(v * 1000, "%.3f").c_str(), Num(v_std * 1000, "%.3f").c_str(),
                  Num(r.corrections.gain[0], "%.5f").c_str(), Num(r.corrections.gain[1], "%.5f").c_str(),
                  Num(r.corrections.gain[2], "%.5f").c_str(), Num(mu_r, "%.5f").c_str(),
                  Num(mu_b, "%.5f").c_str());
    s << buf;
  }
  return s.str();
}

std::string Table2Markdown(const std::vector<Table2Row>& rows, const Table2Options& o) {
  std::ostringstream s;
  char buf[4096];  // the settings paragraph is ~1.2 kB
  const bool modelled =
      std::any_of(rows.begin(), rows.end(), [](const Table2Row& r) { return r.source == "model"; });
  s << "# Table 2: the tree's simulations against lens captures\n\n";
  if (modelled)
    s << "**The captures in rows marked `model` are modelled by wave optics (validate/capture.h), not "
         "photographed.** The paper's photographs are not public; this table measures the tree against an "
         "independent physical model of the same experiment, and the paper's figures stand beside it only as "
         "a "
         "yardstick.\n\n";
  s << "| row | S | C | axis | source | CA SSIM (paper) | CA PSNR dB (paper) | NCA SSIM (paper) | NCA PSNR "
       "dB (paper) "
       "| rays |\n|---|---|---|---|---|---|---|---|---|---|\n";
  for (const Table2Row& r : rows) {
    std::snprintf(
        buf, sizeof buf,
        "| %d | %+.2f | %+.2f | %g | %s | %.4f (%.3f) | %s (%.3f) | %.4f (%.3f) | %s (%.3f) | %d |\n",
        r.paper.row, r.paper.sphere_D, r.paper.cylinder_D, r.paper.axis_deg, r.source.c_str(), r.ca.ssim,
        r.paper.ssim_ca, FormatDecibels(r.ca.psnr, 3).c_str(), r.paper.psnr_ca, r.nca.ssim, r.paper.ssim_nca,
        FormatDecibels(r.nca.psnr, 3).c_str(), r.paper.psnr_nca, r.simulation.rays);
    s << buf;
  }
  const bool any_other = std::any_of(rows.begin(), rows.end(),
                                     [](const Table2Row& r) { return r.corrections_kind != "nominal"; });
  if (any_other) {
    s << "\nThe figures above use each row's fitted corrections (or those read from a file); with the "
         "nominal "
         "(appendix A) corrections instead:\n\n"
         "| row | corrections | CA SSIM fitted / nominal | CA PSNR dB fitted / nominal | NCA SSIM fitted / "
         "nominal "
         "| NCA PSNR dB fitted / nominal |\n|---|---|---|---|---|---|\n";
    for (const Table2Row& r : rows) {
      std::snprintf(buf, sizeof buf, "| %d | %s | %.4f / %.4f | %s / %s | %.4f / %.4f | %s / %s |\n",
                    r.paper.row, r.corrections_kind.c_str(), r.ca.ssim, r.ca_nominal.ssim,
                    FormatDecibels(r.ca.psnr, 3).c_str(), FormatDecibels(r.ca_nominal.psnr, 3).c_str(),
                    r.nca.ssim, r.nca_nominal.ssim, FormatDecibels(r.nca.psnr, 3).c_str(),
                    FormatDecibels(r.nca_nominal.psnr, 3).c_str());
      s << buf;
    }
  }
  const bool any_fit =
      std::any_of(rows.begin(), rows.end(), [](const Table2Row& r) { return r.fit.has_value(); });
  if (any_fit) {
    s << "\nFitted by the calibration (`calibration::CalibrateCapture` on the row's reference and capture, "
         "+- one standard error; nominal: v = "
      << Num(o.vertex_m * 1000, "%.0f") << " mm, transmission " << Num(o.transmission, "%.2f") << ", mu_r "
      << Num(kLensIndex[0], "%.4f") << ", mu_b " << Num(kLensIndex[2], "%.4f")
      << "; green is the reference, mu_g = mu_y):\n\n"
         "| row | v mm | gain R | gain G | gain B | mu_r | mu_b | lateral colour resolved | rms px |\n"
         "|---|---|---|---|---|---|---|---|---|\n";
    for (const Table2Row& r : rows) {
      if (!r.fit) continue;
      const calibration::LensCalibration& f = *r.fit;
      auto pm = [](double v, double sd, const char* fmt) { return Num(v, fmt) + " +- " + Num(sd, fmt); };
      auto index = [&](int ch) {
        return pm(f.refractive_index[ch].value, f.refractive_index[ch].std, "%.4f");
      };
      s << "| " << r.paper.row << " | "
        << pm(f.vertex_distance_m.value * 1000, f.vertex_distance_m.std * 1000, "%.2f") << " | "
        << pm(r.corrections.gain[0], f.gain[0].std, "%.4f") << " | "
        << pm(r.corrections.gain[1], f.gain[1].std, "%.4f") << " | "
        << pm(r.corrections.gain[2], f.gain[2].std, "%.4f") << " | " << index(0) << " | " << index(2) << " | "
        << (f.dispersion_resolved ? "yes" : "no") << " | " << Num(f.rms_residual_px, "%.3f") << " |\n";
    }
  }
  for (const Table2Row& r : rows)
    if (r.corrections.source != Corrections{}.source)
      s << "\nRow " << r.paper.row << " corrections: " << r.corrections.source << ".";
  s << "\n\nCA: the simulation renders each channel with its own effective power S_c = S M (mu_c - 1) / "
       "(mu_y - 1) "
       "from the reference warped by that channel's magnification M_c (lateral colour: nominal M_c = 1 / (1 "
       "- v P_c), "
       "or the fitted per-channel maps where the calibration resolved the dispersion); NCA: all channels at "
       "S M, "
       "warped by green's magnification, as the paper does. Metrics: SSIM (Gaussian 11x11, sigma 1.5, "
       "5-pixel border left out) and PSNR "
       "(pooled MSE) on the 8-bit sRGB images, the capture as reference, as scikit-image computes them.\n\n";
  if (modelled) {
    const CameraModel& c = o.camera;
    const double focal = c.focal_px > 0 ? c.focal_px : o.chart.focal_px;
    std::snprintf(
        buf, sizeof buf,
        "## Settings\n\n"
        "- chart: %dx%d px at %.2f m, focal length %.1f px (the paper's camera: 20 mm over a 4.30 um "
        "pixel), tumbling E rows, fiducials, white patches (`lgtsim chart`)\n"
        "- camera: pupil %.1f mm (f/5), focused at %.2f m, wavelengths 700/510/440 nm, wave-optics PSF "
        "per channel integrated over each pixel\n"
        "- trial lens: vertex distance %.0f mm, transmission %.2f, magnification 1/(1 - v P) per meridian, "
        "chromatic power and lateral colour (a magnification per channel) with mu = 1.4998/1.5085/1.5152 %s\n"
        "- sensor (ISO 100, APS-C): full well %.0f e-, read noise %.1f e-, the chart's white at %.0f %% of "
        "full scale without the lens; shot noise Gaussian with variance = electrons; sRGB, 8-bit, JPEG "
        "quality %d%s\n"
        "- compensation: fitted per row where listed above (magnification per meridian, axis, pose, gain per "
        "channel and refractive indices, from the chart's fiducials and white patches); nominal: "
        "magnification and effective powers from the known lens (appendix A), brightness from the white "
        "patches' ratio per channel\n"
        "- simulation: the tree with one plane at the chart's distance, the camera as the eye "
        "(S = 1/focus + effective power per meridian), pupil-grid rays as listed\n\n",
        o.chart.width, o.chart.height, o.chart.distance_m, focal, c.pupil_mm, c.focus_m, o.vertex_m * 1000,
        o.transmission, c.chromatic ? "(on)" : "(off in the capture)", c.full_well_e, c.read_noise_e,
        c.white_level * 100, c.jpeg_quality, c.noise ? "" : " (noise off)");
    s << buf;
  }
  if (o.assumed_vertex_m >= 0 || o.axis_error_deg != 0) {
    std::snprintf(buf, sizeof buf,
                  "The simulation assumed a vertex distance of %.0f mm and an axis error of %+.1f deg.\n\n",
                  (o.assumed_vertex_m >= 0 ? o.assumed_vertex_m : o.vertex_m) * 1000, o.axis_error_deg);
    s << buf;
  }
  return s.str();
}

std::string Table2Sweeps(const Table2Options& options) {
  Table2Options base = options;
  base.calibrate = false;  // the sweeps vary the nominal compensation's assumptions
  std::ostringstream s;
  s << "sweep,row,value,ssim_ca,psnr_ca,ssim_nca,psnr_nca\n";
  char buf[256];
  auto emit = [&](const std::string& sweep, double value, const std::vector<Table2Row>& rows) {
    for (const Table2Row& r : rows) {
      std::snprintf(buf, sizeof buf, "%s,%d,%g,%.4f,%s,%.4f,%s\n", sweep.c_str(), r.paper.row, value,
                    r.ca.ssim, FormatDecibels(r.ca.psnr, 3).c_str(), r.nca.ssim,
                    FormatDecibels(r.nca.psnr, 3).c_str());
      s << buf;
    }
  };
  // More noise: ISO 100 .. 6400 divides the full well the white fills.
  for (double iso : {100.0, 400.0, 1600.0, 6400.0}) {
    Table2Options o = base;
    o.camera.full_well_e = base.camera.full_well_e * 100 / iso;
    emit("iso", iso, RunTable2(o));
  }
  // A wrong vertex distance in the compensation.
  for (double v_mm : {0.0, 27.0, 81.0, 108.0}) {
    Table2Options o = base;
    o.assumed_vertex_m = v_mm / 1000;
    emit("vertex_mm", v_mm, RunTable2(o));
  }
  // A wrong axis, on the astigmatic rows.
  for (double err : {2.0, 5.0, 10.0, 20.0, 45.0}) {
    Table2Options o = base;
    o.rows = {1, 2, 3};
    o.axis_error_deg = err;
    emit("axis_error_deg", err, RunTable2(o));
  }
  // The paper's 314 rays instead of ~1/6 px spacing (compare with iso,100).
  if (base.rays == 0) {
    Table2Options o = base;
    o.rays = 314;
    emit("rays", 314, RunTable2(o));
  }
  return s.str();
}

}  // namespace lgtsim
