#include "core/spectacle_lens.h"

#include <cmath>
#include <limits>
#include <numbers>
#include <regex>
#include <sstream>
#include <stdexcept>
#include <vector>

#include "core/error.h"

namespace lgtsim {

void ValidateTrialLens(const TrialLens& l) {
  Require(std::isfinite(l.sphere_D) && std::isfinite(l.cylinder_D), "lens powers must be finite");
  Require(std::isfinite(l.axis_deg) && l.axis_deg >= 0 && l.axis_deg <= 180,
          "lens axis must be in 0..180 degrees, got " + std::to_string(l.axis_deg));
  Require(std::isfinite(l.vertex_m) && l.vertex_m >= 0 && l.vertex_m < 1,
          "vertex distance must be in [0, 1) m");
  Require(std::isfinite(l.transmission) && l.transmission > 0 && l.transmission <= 1,
          "lens transmission must be in (0, 1]");
  Require(1 - l.vertex_m * l.PowerAlongAxis() > 0 && 1 - l.vertex_m * l.PowerAcrossAxis() > 0,
          "the lens's focus lies at the camera (1 - v P <= 0): magnification undefined");
}

namespace {
// "-2 -1 x 180": the three numbers as the prescription form writes them.
std::string ExampleOf(const std::vector<double>& v) {
  std::ostringstream o;
  o << v[0] << " " << v[1] << " x " << v[2];
  return o.str();
}
}  // namespace

SphereCylinderAxis ParseSphereCylinderAxis(const std::string& text, const std::string& what,
                                           const std::string& form) {
  const std::string message = "cannot parse " + what + " '" + text + "': expected \"" + form +
                              "\" in diopters and degrees (or a sphere alone)";
  // A sphere alone, or three numbers: sphere and cylinder apart by blanks or
  // one comma, the axis after blanks or one of x, @ or a comma ("1,,0,,0" is
  // no prescription).
  static const std::regex kForm(
      R"(\s*([^\s,xX@]+)(?:(?:\s*,\s*|\s+)([^\s,xX@]+)(?:\s*[xX@,]\s*|\s+)([^\s,xX@]+))?\s*)");
  std::smatch m;
  Require(std::regex_match(text, m, kForm), message);
  std::vector<double> v;
  for (size_t i = 1; i < m.size(); ++i) {
    if (!m[i].matched) continue;
    const std::string tok = m[i].str();
    size_t used = 0;
    try {
      v.push_back(std::stod(tok, &used));
    } catch (const std::logic_error&) {  // invalid_argument, out_of_range
      throw Error(message);
    }
    Require(used == tok.size() && std::isfinite(v.back()), message);
  }
  if (v.size() == 1) return {v[0], 0.0, 0.0};
  // A prescription's form names its axis with an x: "-2 -1 180" could be a
  // typo for "-2 -1 x 18" or "-2 x 180" as well, so it is not guessed.
  Require(form.find(" x ") == std::string::npos || text.find_first_of("xX@") != std::string::npos,
          "cannot parse " + what + " '" + text + "': write the axis after an x, as on a prescription: \"" +
              ExampleOf(v) + "\" (SPH CYL x AXIS, or a sphere alone)");
  return {v[0], v[1], v[2]};
}

TrialLens ParseTrialLens(const std::string& text) {
  const SphereCylinderAxis p = ParseSphereCylinderAxis(text, "trial lens", "S C AXIS");
  TrialLens lens;
  lens.sphere_D = p.sphere_D;
  lens.cylinder_D = p.cylinder_D;
  lens.axis_deg = p.axis_deg;
  Require(lens.axis_deg >= 0 && lens.axis_deg <= 180,
          "trial lens axis must be in [0, 180] degrees, got " + std::to_string(lens.axis_deg));
  return lens;
}

double VertexFromMagnification(double magnification, double power_D, double object_distance_m) {
  if (!(power_D != 0) || !(magnification > 0)) return std::numeric_limits<double>::quiet_NaN();
  const double q = 1 - 1 / magnification;
  const double inverse_distance = std::isfinite(object_distance_m) ? 1 / object_distance_m : 0.0;
  const double disc = 1 - 4 * q * inverse_distance / power_D;
  if (!(disc >= 0)) return std::numeric_limits<double>::quiet_NaN();
  return 2 * q / power_D / (1 + std::sqrt(disc));
}

TrialLens TiltedLens(const TrialLens& lens, double tilt_deg, double tilt_axis_deg, double index) {
  Require(std::isfinite(tilt_deg) && std::abs(tilt_deg) < 60 && std::isfinite(tilt_axis_deg),
          "lens tilt must be finite and under 60 degrees");
  constexpr double kDeg = std::numbers::pi / 180;
  const double t = tilt_deg * kDeg, a = tilt_axis_deg * kDeg, phi = lens.axis_deg * kDeg;
  // Power matrix in a right-handed frame with y up (display angles are counter-clockwise there).
  const cv::Vec2d ua(std::cos(phi), std::sin(phi)), wa(-std::sin(phi), std::cos(phi));
  const cv::Matx22d p = lens.PowerAlongAxis() * (ua * ua.t()) + lens.PowerAcrossAxis() * (wa * wa.t());
  // The tilt frame: rows its axis and the meridian across it.
  const cv::Matx22d r(std::cos(a), std::sin(a), -std::sin(a), std::cos(a));
  const cv::Matx22d d(1, 0, 0, 1 / std::cos(t));
  const double k = 1 + std::sin(t) * std::sin(t) / (2 * index);
  const cv::Matx22d pt = r.t() * (k * (d * (r * p * r.t()) * d)) * r;
  // Eigen decomposition of the symmetric 2 x 2.
  const double tr = pt(0, 0) + pt(1, 1), det = pt(0, 0) * pt(1, 1) - pt(0, 1) * pt(1, 0);
  const double disc = std::sqrt(std::max(0.0, tr * tr / 4 - det));
  const double l1 = tr / 2 + disc, l2 = tr / 2 - disc;
  // Eigenvector angle of l1: tan(2 theta) = 2 p01 / (p00 - p11).
  double th1 = 0.5 * std::atan2(2 * pt(0, 1), pt(0, 0) - pt(1, 1));
  if (disc < 1e-12) th1 = lens.cylinder_D != 0 ? phi : a;  // isotropic: keep the axis
  // Candidates (S along theta, S + C across): (l1 at th1) or (l2 at th1 + 90).
  const double ref_axis = lens.cylinder_D != 0 ? phi : a;
  auto gap = [](double x, double y) {  // angle between two meridians, 0..90 deg
    double g = std::fmod(std::abs(x - y), std::numbers::pi);
    return std::min(g, std::numbers::pi - g);
  };
  TrialLens out = lens;
  bool first = gap(th1, ref_axis) <= gap(th1 + std::numbers::pi / 2, ref_axis);
  if (lens.cylinder_D != 0 && ((l2 - l1) * lens.cylinder_D < 0) == first) first = !first;
  const double axis = first ? th1 : th1 + std::numbers::pi / 2;
  out.sphere_D = first ? l1 : l2;
  out.cylinder_D = first ? l2 - l1 : l1 - l2;
  double deg = std::fmod(axis / kDeg, 180.0);
  if (deg < 0) deg += 180;
  out.axis_deg = deg;
  return out;
}

LensOptics LensOpticsFor(const TrialLens& lens, bool chromatic, double d) {
  ValidateTrialLens(lens);
  Require(!(d <= lens.vertex_m), "the chart must lie beyond the lens (distance > vertex distance)");
  LensOptics o;
  const double pa = lens.PowerAlongAxis(), pc = lens.PowerAcrossAxis(), v = lens.vertex_m;
  o.mag_axis = SpectacleMagnification(pa, v, d);
  o.mag_across = SpectacleMagnification(pc, v, d);
  o.nominal_axis_D = EffectivePower(pa, v);
  o.nominal_across_D = EffectivePower(pc, v);
  for (int c = 0; c < 3; ++c) {
    const double mu = chromatic ? kLensIndex[c] : kLensIndexYellow;
    o.power_axis_D[c] = ChromaticPower(o.nominal_axis_D, mu);
    o.power_across_D[c] = ChromaticPower(o.nominal_across_D, mu);
    // Lateral colour: eq. 5 with the channel's own power.
    o.mag_axis_c[c] = SpectacleMagnification(ChromaticPower(pa, mu), v, d);
    o.mag_across_c[c] = SpectacleMagnification(ChromaticPower(pc, mu), v, d);
  }
  return o;
}

cv::Matx23d MagnificationMap(double mag_axis, double mag_across, double axis_deg, const cv::Point2d& centre) {
  const double phi = axis_deg * std::numbers::pi / 180;
  // The axis direction in image coordinates (y down) and its perpendicular.
  const cv::Vec2d u(std::cos(phi), -std::sin(phi)), w(std::sin(phi), std::cos(phi));
  const cv::Matx22d A = mag_axis * (u * u.t()) + mag_across * (w * w.t());
  const cv::Vec2d c(centre.x, centre.y);
  const cv::Vec2d t = c - A * c;
  return {A(0, 0), A(0, 1), t[0], A(1, 0), A(1, 1), t[1]};
}

cv::Matx23d MagnificationMap(double mag_axis, double mag_across, double axis_deg, cv::Size size) {
  return MagnificationMap(mag_axis, mag_across, axis_deg,
                          cv::Point2d((size.width - 1) / 2.0, (size.height - 1) / 2.0));
}

}  // namespace lgtsim
