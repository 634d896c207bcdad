// The eye being simulated (optics-model.md, "Eye" and "Rays"). A Refraction
// is the refractive error in the paper's sign: sphere S (diopters, positive
// = myopia, a relaxed eye focuses at 1/S m), cylinder C (diopters, the extra
// power perpendicular to the axis) and axis phi (degrees counter-clockwise
// from the horizontal as displayed, x right, y up). The meridian along phi has
// power S, the one along phi + 90 has S + C. A spectacle prescription (Rx,
// clinical sign) is the negated error with the same axis; plus- and
// minus-cylinder forms describe one eye. Accommodation a >= 0 adds to both
// meridians. An Eye also has a pupil diameter in millimetres.
//
// PupilRay implements the paper's eqs. 1-3: a ray from pupil point p (metres,
// display frame) with slope s; at the plane of dioptric distance D its angular
// offset is p D + s, i.e. pixel offset f_px (p D + s), y flipped for rows.
#pragma once
#include <string>
#include <vector>

namespace lgtsim {

struct Refraction {
  double sphere_D = 0;    // S, paper sign (+ = myopia)
  double cylinder_D = 0;  // C, extra power along axis + 90
  double axis_deg = 0;    // phi, in [0, 180]
};

// Spectacle prescription (clinical sign) -> refractive error: S = -sph, C = -cyl.
Refraction FromPrescription(double rx_sphere_D, double rx_cylinder_D, double axis_deg);
// Parses "SPH CYL x AXIS" (e.g. "-0.50 -1.00 x 20"; "x" optional, "SPH" alone is
// a sphere) as a spectacle prescription; throws on anything else.
Refraction ParsePrescription(const std::string& rx);
// The same refraction with the cylinder sign flipped (transposed form).
Refraction Transposed(const Refraction& r);

// Hofstetter's mean amplitude of accommodation: 18.5 - 0.3 * age, at least 0.
double HofstetterAmplitude(double age_years);
// Accommodation to focus at `focus_m`: clamp(1/focus - (S + C/2), 0, amplitude).
// `amplitude_D` < 0 means unlimited.
double AccommodationFor(const Refraction& r, double focus_m, double amplitude_D);

struct Eye {
  Refraction refraction;
  double pupil_mm = 4.0;
  double accommodation_D = 0.0;
  double PowerAlongAxis() const { return refraction.sphere_D + accommodation_D; }
  double PowerAcrossAxis() const { return refraction.sphere_D + refraction.cylinder_D + accommodation_D; }
};

// Throws unless the eye is physical: finite values, pupil > 0, axis in [0, 180],
// accommodation >= 0.
void ValidateEye(const Eye& eye);

struct PupilRay {
  double px, py;  // start on the pupil, metres, display frame (x right, y up)
  double sx, sy;  // slope: lateral metres per metre of depth
};

// Rays for pupil points given in the axis frame on the unit disc (x' along phi),
// scaled to the pupil radius, eqs. 1-3: x'_d = -x'_s (S + a), y'_d = -y'_s (S + C + a),
// both rotated by phi into the display frame.
std::vector<PupilRay> TraceEyeRays(const Eye& eye, const std::vector<std::pair<double, double>>& unit_disc_points);

struct CellOffset {
  int dx, dy;  // image columns right, rows down
};
// The ray's cell at the plane of dioptric distance D: round(f_px (p D + s)), y flipped.
// Rounding is half away from zero (std::lround), the same in every method.
CellOffset CellAt(const PupilRay& ray, double diopters, double focal_px);

}  // namespace lgtsim
