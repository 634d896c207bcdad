// What the photographs alone cannot show (calibration/capture_inputs.h,
// lens_calibration.h's CalibrationOptions): the exposure between the shots,
// the camera's tone curve without a step wedge, the cylinder's axis against
// the nominal one, and the lens's tilt; each corrected where it is known,
// measured where the images show it, and otherwise a stated term of the
// standard errors, with a warning that names it.
#include <OpenImageIO/imageio.h>

#include <algorithm>
#include <cmath>
#include <sstream>

#include "calibration/fit_steps.h"
#include "core/error.h"

namespace lgtsim::calibration {

std::optional<ExposureSettings> ReadExposureSettings(const std::string& path) {
  auto in = OIIO::ImageInput::open(path);
  if (!in) throw InputError("cannot read the metadata of '" + path + "': " + OIIO::geterror());
  const OIIO::ImageSpec& s = in->spec();
  ExposureSettings e;
  e.time_s = s.get_float_attribute("ExposureTime", 0);
  e.f_number = s.get_float_attribute("FNumber", 0);
  e.iso = s.get_float_attribute("Exif:PhotographicSensitivity", 0);
  if (!(e.iso > 0)) e.iso = s.get_float_attribute("Exif:ISOSpeedRatings", 0);
  in->close();
  if (!(std::isfinite(e.iso) && e.iso > 0)) e.iso = 0;
  for (double v : {e.time_s, e.f_number})
    if (!(std::isfinite(v) && v > 0)) return std::nullopt;
  return e;
}

std::optional<double> ExposureRatio(const std::optional<ExposureSettings>& reference,
                                    const std::optional<ExposureSettings>& capture) {
  if (!reference || !capture || ((reference->iso > 0) != (capture->iso > 0))) return std::nullopt;
  const double iso = reference->iso > 0 ? capture->iso / reference->iso : 1.0;
  return capture->time_s / reference->time_s * std::pow(reference->f_number / capture->f_number, 2) * iso;
}

LensTilt ParseLensTilt(const std::string& text) {
  std::string t = text;
  for (char& c : t)
    if (c == ',') c = ' ';
  std::istringstream in(t);
  LensTilt tilt;
  std::string rest;
  const bool ok = static_cast<bool>(in >> tilt.deg) && (in >> tilt.axis_deg || in.eof()) && !(in >> rest);
  Require(ok && std::isfinite(tilt.deg) && std::abs(tilt.deg) < 60 && std::isfinite(tilt.axis_deg) &&
              tilt.axis_deg >= 0 && tilt.axis_deg <= 180,
          "--tilt wants DEG or DEG,AXIS (|DEG| < 60, AXIS in 0..180 degrees), got '" + text + "'");
  return tilt;
}

namespace detail {

namespace {

constexpr const char* kChannel[3] = {"red", "green", "blue"};

bool IsSphere(const TrialLens& l, const CalibrationOptions& opt) {
  return std::abs(l.PowerAlongAxis() - l.PowerAcrossAxis()) < opt.min_scale_power_difference_D;
}

// v and the indices refitted (step 3) with `lens` in place of the fitted
// one; NaN where the refit fails (a v under the mount's 5 mm).
std::array<double, 3> RefitVertex(const TrialLens& lens, const CalibrationOptions& opt,
                                  const LensCalibration& out) {
  LensCalibration a = out;
  a.warnings.clear();
  try {
    FitVertexAndDispersion(lens, opt, a);
  } catch (const Error&) {
    return {kNaN, kNaN, kNaN};
  }
  return {a.vertex_distance_m.value, a.refractive_index[0].value, a.refractive_index[2].value};
}

// The largest change of v and the indices over tilts of `deg` about `axes`.
std::array<double, 3> TiltChange(const TrialLens& lens, double deg, const std::vector<double>& axes,
                                 const CalibrationOptions& opt, const LensCalibration& out) {
  std::array<double, 3> worst{};
  const std::array<double, 3> base = {out.vertex_distance_m.value, out.refractive_index[0].value,
                                      out.refractive_index[2].value};
  for (double axis : axes) {
    const std::array<double, 3> t = RefitVertex(TiltedLens(lens, deg, axis), opt, out);
    for (int i = 0; i < 3; ++i)
      if (std::isfinite(t[i])) worst[i] = std::max(worst[i], std::abs(t[i] - base[i]));
  }
  return worst;
}

void AddTiltTerm(const std::array<double, 3>& term, LensCalibration& out) {
  Estimate* e[3] = {&out.vertex_distance_m, &out.refractive_index[0], &out.refractive_index[2]};
  for (int i = 0; i < 3; ++i) {
    e[i]->budget.tilt = term[i];
    e[i]->std = e[i]->budget.Total();
  }
}

// A sphere's tilt from its green meridians: 1 / M = 1 - v P (1 - v / d) per
// meridian, and a tilt t about the axis meridian makes the other's power
// sec^2 t times it, so tan^2 t = (1 / M_a - 1 / M_p) / (1 - 1 / M_a) (+: about
// the axis meridian; -: across it, the roles swapped).
void MeasureSphereTilt(LensCalibration& out) {
  const Estimate &ma = out.magnification[1][0], &mp = out.magnification[1][1];
  const double a = 1 / ma.value, p = 1 / mp.value;
  auto sd = [](const Estimate& m) {
    return std::hypot(m.budget.statistical, m.budget.jpeg) / (m.value * m.value);
  };
  const bool about_axis = a > p;
  const double q = about_axis ? 1 - a : 1 - p;  // the unchanged meridian's v P (1 - v / d)
  const double tau = (a - p) / q;
  const double d_big = std::abs((about_axis ? 1 - p : 1 - a) / (q * q)), d_small = 1 / std::abs(q);
  const double tau_sd =
      std::hypot(d_big * (about_axis ? sd(ma) : sd(mp)), d_small * (about_axis ? sd(mp) : sd(ma)));
  out.tilt_tan2 = {tau, tau_sd, std::isfinite(tau) && std::isfinite(tau_sd) && q != 0};
  if (!out.tilt_tan2.observable) return;
  out.tilt_deg = std::atan(std::sqrt(std::abs(tau))) / kDeg;
  out.tilt_axis_deg =
      std::fmod(out.lens.axis_deg + out.axis_offset_deg.value + (tau >= 0 ? 0.0 : 90.0) + 180, 180);
}

}  // namespace

TrialLens FittedLens(const TrialLens& nominal, const CalibrationOptions& opt) {
  if (!opt.tilt || opt.tilt->deg == 0) return nominal;
  return TiltedLens(nominal, opt.tilt->deg, opt.tilt->axis_deg);
}

namespace {

double TiltFromTan2(double tau) { return std::atan(std::sqrt(std::abs(tau))) / kDeg; }

// A sphere: the tilt its meridians show, the given one checked against it.
void SphereTilt(const CalibrationOptions& opt, LensCalibration& out) {
  const TrialLens& lens = out.nominal_lens;
  const Estimate& tau = out.tilt_tan2;
  const double lo = TiltFromTan2(std::abs(tau.value) - tau.std),
               hi = TiltFromTan2(std::abs(tau.value) + tau.std);
  if (opt.tilt) {
    // Fitted with the measured tilt: the anisotropy pins it far better than
    // it is given (a degree off at 10 deg is 20 % of the induced cylinder,
    // which v would then take up); the term is its standard error's effect.
    std::array<double, 3> w{};
    for (double deg : {lo, hi}) {
      const std::array<double, 3> c = TiltChange(lens, deg, {out.tilt_axis_deg}, opt, out);
      for (int i = 0; i < 3; ++i) w[i] = std::max(w[i], c[i]);
    }
    AddTiltTerm(w, out);
    const double given = std::abs(opt.tilt->deg);
    if (std::abs(out.tilt_deg - given) > std::max(3 * (hi - lo) / 2, opt.given_tilt_tolerance_deg))
      out.warnings.push_back("the lens's meridians show a tilt of " + Fmt(out.tilt_deg, 3) +
                             " deg about the " + Fmt(out.tilt_axis_deg, 3) + " deg meridian, not the " +
                             Fmt(given, 3) + " deg given (--tilt): the fit uses the measured one");
    return;
  }
  out.tilt_suspected = std::abs(tau.value) > 3 * tau.std;
  // The term: the detected tilt's whole effect on v, or that of a tilt of the data's standard error.
  const double t = out.tilt_suspected ? out.tilt_deg : TiltFromTan2(tau.std);
  AddTiltTerm(TiltChange(lens, t, {out.tilt_axis_deg}, opt, out), out);
  if (!out.tilt_suspected) return;
  const std::array<double, 3> v = RefitVertex(TiltedLens(lens, out.tilt_deg, out.tilt_axis_deg), opt, out);
  const double aniso = 100 * (out.magnification[1][1].value / out.magnification[1][0].value - 1);
  out.warnings.push_back(
      "the spherical lens magnifies " + Fmt(std::abs(aniso), 3) + " % more " +
      (aniso > 0 ? "across its axis than along it" : "along its axis than across it") + " (" +
      Fmt(std::abs(tau.value) / tau.std, 3) + " standard errors): the data prefer a lens tilted by " +
      Fmt(out.tilt_deg, 3) + " deg about the " + Fmt(out.tilt_axis_deg, 3) +
      " deg meridian, which --tilt did not give (or a cylinder the nominal lens does not have); with that "
      "tilt v would be " +
      Fmt(v[0] * 1000) +
      " mm. The tilt's effect is in v's standard error; square the lens to the camera or give --tilt " +
      Fmt(out.tilt_deg, 3) + "," + Fmt(out.tilt_axis_deg, 3));
}

}  // namespace

void VertexStep(const CalibrationOptions& opt, LensCalibration& out) {
  const TrialLens& lens = out.nominal_lens;
  const bool sphere = IsSphere(lens, opt);
  if (sphere && std::abs(lens.PowerAlongAxis()) >= opt.min_power_D) {
    MeasureSphereTilt(out);
    if (opt.tilt && out.tilt_tan2.observable) out.lens = TiltedLens(lens, out.tilt_deg, out.tilt_axis_deg);
  }
  FitVertexAndDispersion(out.lens, opt, out);
  if (!out.vertex_distance_m.observable) return;
  if (sphere) {
    if (out.tilt_tan2.observable) SphereTilt(opt, out);
    return;
  }
  const double axis = out.lens.axis_deg;
  if (opt.tilt) {  // given: its tolerance, about the given axis
    const double t = opt.tilt->deg, tol = opt.given_tilt_tolerance_deg;
    std::array<double, 3> w{};
    for (double deg : {t - tol, t + tol}) {
      const std::array<double, 3> c = TiltChange(lens, deg, {opt.tilt->axis_deg}, opt, out);
      for (int i = 0; i < 3; ++i) w[i] = std::max(w[i], c[i]);
    }
    AddTiltTerm(w, out);
    return;
  }
  // A cylinder: its two meridians and the camera scale leave no room to see a tilt.
  const std::vector<double> axes = {axis, std::fmod(axis + 90, 180), 0, 90, 45, 135};
  // A bound, not a random error (a tilt only adds power): beside v, not in its standard error.
  const std::array<double, 3> term = TiltChange(lens, opt.tilt_tolerance_deg, axes, opt, out);
  const std::array<double, 3> twice = TiltChange(lens, 2 * opt.tilt_tolerance_deg, axes, opt, out);
  out.tilt_halfwidth = term;
  out.warnings.push_back(
      "a tilt of the lens cannot be told from a cylinder's vertex distance (the camera scale takes it up): "
      "a tilt of up to " +
      Fmt(opt.tilt_tolerance_deg, 3) + " deg moves v by up to " + Fmt(term[0] * 1000, 2) +
      " mm (vertex_distance_tilt_halfwidth_mm, beside its standard error); a tilt of " +
      Fmt(2 * opt.tilt_tolerance_deg, 3) + " deg moves v by up to " + Fmt(twice[0] * 1000, 2) +
      " mm (a frame's pantoscopic tilt of 8-10 deg, more): square the lens to the camera, or give --tilt "
      "DEG,AXIS");
}

// 1e. The measured blur against the nominal lens's defocus: a geometric
// pillbox of radius f D |F M| / 2 per meridian (f the focal length in px, D
// the aperture diameter, F M the effective power), whose second moments
// give the radius sqrt((b_axis^2 + b_across^2) / 2) that EstimateBlur
// measures. They agree within 3 standard errors of the measurement plus
// CalibrationOptions::blur_tolerance of the expectation plus 0.5 px (aperture
// and focus not exactly known, diffraction, the windows' truncation of the
// blurred dots' tails), plus 2 px for JPEG inputs. A wrong nominal power (or no lens) breaks that:
// warned, refused with `strict_blur`.
void CheckBlur(const Blur& b, const TrialLens& lens, double focal_px, const CalibrationOptions& opt,
               LensCalibration& out) {
  if (!(focal_px > 0) || !(opt.camera_pupil_mm > 0)) {
    out.warnings.push_back(
        "the blur was not checked against the nominal lens: the focal length in pixels is not "
        "known (no layout, no --focal-px)");
    return;
  }
  const double px_per_d = 0.5 * focal_px * opt.camera_pupil_mm * 1e-3;
  const double ba = px_per_d * std::abs(EffectivePower(lens.PowerAlongAxis(), lens.vertex_m));
  const double bp = px_per_d * std::abs(EffectivePower(lens.PowerAcrossAxis(), lens.vertex_m));
  out.blur_expected_px = std::sqrt((ba * ba + bp * bp) / 2);
  out.blur_std_px = b.capture_std_px;
  // JPEG's 8 x 8 quantisation widens a blurred, low-contrast dot's second
  // moments more than a sharp one's: measured up to +1.4 px on validate's
  // captures (JPEG 90, the -0.5 D cylinder's 3.2 px blur); 2 px allowed.
  const double allowed = 3 * b.capture_std_px + opt.blur_tolerance * out.blur_expected_px + 0.5 +
                         (opt.jpeg_systematics ? 2.0 : 0.0);
  out.blur_agrees = std::abs(b.capture_px - out.blur_expected_px) <= allowed;
  if (out.blur_agrees) return;
  const std::string message = "the capture's blur (radius " + Fmt(b.capture_px, 3) + " +- " +
                              Fmt(b.capture_std_px, 2) + " px) disagrees with the nominal lens's defocus (" +
                              Fmt(out.blur_expected_px, 3) + " px for " + Fmt(lens.sphere_D) + " " +
                              Fmt(lens.cylinder_D) + " D at an aperture of " + Fmt(opt.camera_pupil_mm) +
                              " mm, allowed +- " + Fmt(allowed, 2) +
                              " px): is the nominal lens right, and the capture taken through it?";
  Require(!opt.strict_blur, "calibration: " + message + " (refused: --strict)");
  out.warnings.push_back(message);
}

// A white-balance change between the shots multiplies each channel as the
// lens's transmission does, so the gain carries it; what gives it away is
// colour: a clear lens is grey within max_lens_colour_change, a white
// balance (auto, or another preset) moves red / green or blue / green by
// several per cent. Beyond that and 3 standard errors: warned of, reported.
void CheckGainColour(const CalibrationOptions& opt, LensCalibration& out) {
  if (!out.gain[1].observable) return;
  const Estimate& g = out.gain[1];
  for (int ch : {0, 2}) {
    const Estimate& c = out.gain[ch];
    const double ratio = c.value / g.value, sd = ratio * std::hypot(c.std / c.value, g.std / g.value);
    if (std::abs(ratio - 1) <= opt.max_lens_colour_change + 3 * sd) continue;
    out.white_balance_change_suspected = true;
    out.warnings.push_back(std::string(ch == 0 ? "red" : "blue") + " / green of the gains is " + Fmt(ratio) +
                           " (+- " + Fmt(sd, 2) + "), more coloured than a clear lens (within " +
                           Fmt(100 * opt.max_lens_colour_change, 2) +
                           " %): a white-balance change between the shots (or a tinted lens)? The gains "
                           "include it; lock the white balance");
    return;
  }
}
void CheckAxis(const CalibrationOptions& opt, LensCalibration& out) {
  if (IsSphere(out.lens, opt)) return;
  const Estimate& d = out.axis_offset_deg;
  if (!(std::abs(d.value) > std::max(3 * d.std, opt.max_axis_offset_deg))) return;
  out.axis_offset_suspected = true;
  out.warnings.push_back(
      "the fitted cylinder axis is " + Fmt(d.value, 3) + " +- " + Fmt(d.std, 2) +
      " deg off the nominal one (" + Fmt(out.lens.axis_deg, 4) +
      " deg in the camera's view): is the nominal axis right (the trial frame's axis is 180 - the camera's "
      "view), or did the lens turn in its holder? The fit follows the photographs' axis");
}

void ApplyExposure(const CalibrationOptions& opt, LensCalibration& out) {
  const std::optional<double> meta = ExposureRatio(opt.exposure[0], opt.exposure[1]);
  if (opt.exposure_ratio) {
    Require(std::isfinite(*opt.exposure_ratio) && *opt.exposure_ratio > 0,
            "the exposure ratio must be finite and > 0");
    out.exposure_ratio = *opt.exposure_ratio, out.exposure_source = "given";
  } else if (meta) {
    out.exposure_ratio = *meta, out.exposure_source = "metadata";
  } else if (opt.exposure[0] || opt.exposure[1]) {
    out.warnings.push_back(
        "the two files' metadata do not both state the exposure (time, f-number, and ISO in both or "
        "neither): "
        "the shots are taken as exposed alike; give --exposure-ratio if they were not");
  }
  if (!out.gain[0].observable) return;
  for (Estimate& g : out.gain) {
    const double r = out.exposure_ratio;
    g.value /= r;
    ErrorBudget& b = g.budget;
    for (double* t : {&b.statistical, &b.camera_scale, &b.distortion, &b.vignetting, &b.quantisation, &b.jpeg,
                      &b.tone_curve, &b.tilt})
      *t /= r;
    b.exposure = g.value * opt.exposure_tolerance;
    g.std = b.Total();
  }
}

void CheckGains(const CalibrationOptions& opt, LensCalibration& out) {
  if (!out.gain[0].observable) return;
  if (!opt.linear_input && !out.tone_curve_fitted) {
    // The assumed curve's log-log slope off by a fraction e at the white:
    // a ratio g reads as g^(1 + e), off by about |e ln g|.
    double worst = 0;
    for (Estimate& g : out.gain) {
      g.budget.tone_curve = g.value * std::abs(std::log(g.value)) * opt.tone_slope_tolerance;
      g.std = g.budget.Total();
      worst = std::max(worst, g.budget.tone_curve / g.value);
    }
    out.warnings.push_back(
        "no step wedge in the layout and the images are not linear: the camera's tone curve is taken as "
        "sRGB's, and a camera curve whose slope differs from it by " +
        Fmt(100 * opt.tone_slope_tolerance, 2) + " % moves the gains by up to " + Fmt(100 * worst, 2) +
        " % (in their standard errors); shoot RAW or linear TIFF, or print the chart with its step wedge");
  }
  // Low JPEG qualities: the tables' flat-area error is in the gains' standard errors; said aloud.
  double jpeg_worst = 0;
  for (const Estimate& g : out.gain) jpeg_worst = std::max(jpeg_worst, g.budget.jpeg / g.value);
  if (jpeg_worst > opt.max_gain_jpeg_term) {
    std::string tables;
    for (int i = 0; i < 2; ++i)
      if (const auto& q = opt.jpeg_quantisation[i])
        tables += std::string(i == 0 ? " reference" : " capture") + " DC steps " +
                  std::to_string(q->luma_dc) + "/" + std::to_string(q->chroma_dc) + " chroma " +
                  (q->chroma_subsampling_h * q->chroma_subsampling_v > 1 ? "subsampled " : "full ") +
                  std::to_string(q->chroma_subsampling_h) + "x" + std::to_string(q->chroma_subsampling_v) +
                  ";";
    out.warnings.push_back(
        "the JPEG quantisation leaves the gains uncertain by up to " + Fmt(100 * jpeg_worst, 2) +
        " % (in their standard errors;" + tables +
        " quality and chroma subsampling): shoot at quality >= 90 with full chroma, or RAW");
  }
  for (int ch = 0; ch < 3; ++ch) {
    const Estimate& g = out.gain[ch];
    Require(!(g.value > 1 + 3 * g.std),
            std::string("calibration: the ") + kChannel[ch] + " gain is " + Fmt(g.value, 5) + " +- " +
                Fmt(g.std, 2) +
                ": more light through the lens than without it, which no lens gives. "
                "Most likely the capture was exposed more than the reference (exposure time, aperture, "
                "ISO or auto exposure changed between the shots" +
                (out.exposure_source == "assumed" ? std::string(", and no exposure ratio is known") : "") +
                "): lock the exposure, keep the files' metadata, or give --exposure-ratio");
  }
  if (out.exposure_source != "assumed") return;
  for (int ch = 0; ch < 3; ++ch) {
    const Estimate& g = out.gain[ch];
    if (!(g.value < opt.min_clear_transmission - 3 * g.std)) continue;
    out.warnings.push_back(
        std::string("the ") + kChannel[ch] + " gain " + Fmt(g.value, 4) +
        " is below what a clear lens transmits ("
        ">= " +
        Fmt(opt.min_clear_transmission, 3) +
        "), with the shots' exposures unknown: the reference "
        "exposed more than the capture (exposure time, aperture, ISO or auto exposure), or a tinted lens? "
        "Lock the exposure, keep the files' metadata, or give --exposure-ratio");
    return;
  }
}

}  // namespace detail

}  // namespace lgtsim::calibration
