#include "core/eye.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

#include "core/error.h"
#include "core/spectacle_lens.h"
#include "core/zernike.h"

namespace lgtsim {

double DisplayAxisFromClinical(double alpha) {
  Require(std::isfinite(alpha) && alpha >= 0 && alpha <= 180,
          "a clinical axis must be in [0, 180] degrees, got " + std::to_string(alpha));
  return std::fmod(180.0 - alpha, 180.0);
}

Refraction FromPrescription(double sph, double cyl, double clinical_axis) {
  return Refraction{-sph, -cyl, DisplayAxisFromClinical(clinical_axis)};
}

Refraction ParsePrescription(const std::string& rx) {
  // core/spectacle_lens.h
  const SphereCylinderAxis p = ParseSphereCylinderAxis(rx, "prescription", "SPH CYL x AXIS");
  return FromPrescription(p.sphere_D, p.cylinder_D, p.axis_deg);
}

PowerMatrix ToPowerMatrix(const Refraction& r) {
  const double phi = r.axis_deg * std::numbers::pi / 180.0;
  const double nx = -std::sin(phi), ny = std::cos(phi);  // along phi + 90
  return {r.sphere_D + r.cylinder_D * nx * nx, r.cylinder_D * nx * ny, r.sphere_D + r.cylinder_D * ny * ny};
}

Refraction FromPowerMatrix(const PowerMatrix& m) {
  // Eigenvalues lo <= hi; the axis (power lo = S) is lo's eigenvector, C = hi - lo >= 0.
  const double mean = (m.xx + m.yy) / 2, half_diff = (m.xx - m.yy) / 2;
  const double radius = std::hypot(half_diff, m.xy);
  const double lo = mean - radius, hi = mean + radius;
  if (radius == 0) return Refraction{mean, 0, 0};
  // hi's eigenvector is at angle theta = atan2(xy, half_diff) / 2; the axis is 90 deg from it.
  double axis = std::atan2(m.xy, half_diff) / 2 * 180.0 / std::numbers::pi + 90.0;
  axis = std::fmod(axis + 360.0, 180.0);
  return Refraction{lo, hi - lo, axis};
}

Refraction Transposed(const Refraction& r) {
  double axis = r.axis_deg + 90.0;
  if (axis > 180.0) axis -= 180.0;
  return Refraction{r.sphere_D + r.cylinder_D, -r.cylinder_D, axis};
}

double HofstetterAmplitude(double age) {
  Require(std::isfinite(age) && age >= 0 && age < 150, "age must be in [0, 150) years");
  return std::max(0.0, 18.5 - 0.3 * age);
}

AccommodationPlan PlanAccommodation(const Refraction& r, double focus_m, double amplitude_D) {
  Require(std::isfinite(focus_m) && focus_m > 0, "focus distance must be a positive number of metres");
  return PlanAccommodationAt(r, 1.0 / focus_m, amplitude_D);
}

AccommodationPlan PlanAccommodationAt(const Refraction& r, double target_D, double amplitude_D) {
  Require(std::isfinite(target_D) && target_D > 0, "the target's dioptric distance must be > 0");
  AccommodationPlan p;
  p.target_D = target_D;
  p.needed_D = p.target_D - (r.sphere_D + r.cylinder_D / 2.0);
  p.amplitude_D = amplitude_D;
  const double hi = amplitude_D < 0 ? std::numeric_limits<double>::infinity() : amplitude_D;
  p.accommodation_D = std::clamp(p.needed_D, 0.0, hi);
  p.target_defocus_D = p.needed_D - p.accommodation_D;
  return p;
}

double AccommodationFor(const Refraction& r, double focus_m, double amplitude_D) {
  return PlanAccommodation(r, focus_m, amplitude_D).accommodation_D;
}

void ValidateEye(const Eye& e) {
  const Refraction& r = e.refraction;
  Require(std::isfinite(r.sphere_D) && std::isfinite(r.cylinder_D), "sphere and cylinder must be finite");
  Require(std::isfinite(r.axis_deg) && r.axis_deg >= 0 && r.axis_deg <= 180,
          "axis must be in [0, 180] degrees, got " + std::to_string(r.axis_deg));
  Require(std::isfinite(e.pupil_mm) && e.pupil_mm > 0,
          "pupil diameter must be > 0 mm, got " + std::to_string(e.pupil_mm));
  Require(std::isfinite(e.accommodation_D) && e.accommodation_D >= 0, "accommodation must be >= 0 D");
  Require(!e.higher_order || e.higher_order->pupil_mm() >= e.pupil_mm * (1 - 1e-12),
          "the higher-order aberrations must be stated over a pupil no smaller than the eye's");
}

double MaxRayOffsetPx(const Eye& e, double D, double focal_px) {
  const double defocus = std::max(std::abs(D - e.PowerAlongAxis()), std::abs(D - e.PowerAcrossAxis()));
  return focal_px * (e.pupil_mm * 1e-3 / 2 * defocus + (e.higher_order ? e.higher_order->MaxSlope() : 0.0));
}

std::vector<PupilRay> TraceEyeRays(const Eye& eye, const std::vector<std::pair<double, double>>& pts) {
  const double radius_m = eye.pupil_mm * 1e-3 / 2.0;
  const double phi = eye.refraction.axis_deg * std::numbers::pi / 180.0;
  const double c = std::cos(phi), s = std::sin(phi);
  const double p_axis = eye.PowerAlongAxis(), p_across = eye.PowerAcrossAxis();
  std::vector<PupilRay> rays;
  rays.reserve(pts.size());
  const HigherOrderWavefront* hoa = eye.higher_order.get();
  for (auto [u, v] : pts) {
    const double xs = u * radius_m, ys = v * radius_m;    // axis frame
    const double xd = -xs * p_axis, yd = -ys * p_across;  // eq. 3
    PupilRay ray{c * xs - s * ys, s * xs + c * ys,        // eq. 1
                 c * xd - s * yd, s * xd + c * yd};       // eq. 2
    if (hoa) {                                            // rays are normal to the wavefront
      const auto g = hoa->Gradient(ray.px, ray.py);
      ray.sx -= g[0];
      ray.sy -= g[1];
    }
    rays.push_back(ray);
  }
  return rays;
}

CellOffset CellAt(const PupilRay& r, double D, double f) {
  return {static_cast<int>(std::lround(f * (r.px * D + r.sx))),
          static_cast<int>(std::lround(-f * (r.py * D + r.sy)))};
}

}  // namespace lgtsim
