// The eye being simulated (optics-model.md, "Eye" and "Rays"). A Refraction
// is the refractive error in the paper's sign: sphere S (diopters, positive
// = myopia, a relaxed eye focuses at 1/S m), cylinder C (diopters, the extra
// power perpendicular to the axis) and axis phi (degrees counter-clockwise
// from the horizontal as displayed, x right, y up). The meridian along phi has
// power S, the one along phi + 90 has S + C. A spectacle prescription (Rx,
// clinical sign) is the negated error; its axis is clinical (ISO 8429, the
// lens seen from outside, by a person facing the wearer) and appears mirrored
// in the wearer's view: display phi = (180 - alpha) mod 180. Plus- and
// minus-cylinder forms describe one eye. Accommodation a >= 0 adds to both
// meridians. An Eye also has a pupil diameter in millimetres.
//
// PowerMatrix is the thin-lens (dioptric power) matrix of a sphero-cylinder
// in the display frame; powers of thin lenses in contact add as matrices, so
// oblique combinations are exact (Long 1976; Harris 1997, "Dioptric power").
//
// PupilRay implements the paper's eqs. 1-3: a ray from pupil point p (metres,
// display frame) with slope s; at the plane of dioptric distance D its angular
// offset is p D + s, i.e. pixel offset f_px (p D + s), y flipped for rows.
#pragma once
#include <cmath>
#include <map>
#include <memory>
#include <string>
#include <vector>

namespace lgtsim {

// Zernike coefficients (core/zernike.h): OSA/ANSI single index j, micrometres,
// over a pupil of `pupil_mm` diameter.
struct ZernikeWavefront {
  double pupil_mm = 0;                    // diameter the coefficients are stated over
  std::map<int, double> coefficients_um;  // by OSA index j
};
class HigherOrderWavefront;  // core/zernike.h

struct Refraction {
  double sphere_D = 0;    // S, paper sign (+ = myopia)
  double cylinder_D = 0;  // C, extra power along axis + 90
  double axis_deg = 0;    // phi, in [0, 180]
  bool operator==(const Refraction&) const = default;
};

// ISO 8429 clinical axis alpha (0..180, as seen facing the wearer) -> the
// display angle of the same meridian in the wearer's view, (180 - alpha) mod
// 180. The map is its own inverse. Throws outside [0, 180].
double DisplayAxisFromClinical(double clinical_axis_deg);

// Spectacle prescription (clinical sign, clinical axis) -> refractive error:
// S = -sph, C = -cyl, phi = DisplayAxisFromClinical(axis).
Refraction FromPrescription(double rx_sphere_D, double rx_cylinder_D, double clinical_axis_deg);
// Parses "SPH CYL x AXIS" (e.g. "-0.50 -1.00 x 20"; "x" optional, "SPH" alone is
// a sphere) as a spectacle prescription; throws on anything else, or a
// clinical axis outside [0, 180].
Refraction ParsePrescription(const std::string& rx);
// The same refraction with the cylinder sign flipped (transposed form).
Refraction Transposed(const Refraction& r);

// Symmetric dioptric power matrix [[xx, xy], [xy, yy]] in the display frame
// (x right, y up). A refraction's matrix is S I + C n n^T with n the unit
// vector along phi + 90.
struct PowerMatrix {
  double xx = 0, xy = 0, yy = 0;
  PowerMatrix operator+(const PowerMatrix& o) const { return {xx + o.xx, xy + o.xy, yy + o.yy}; }
  PowerMatrix operator-(const PowerMatrix& o) const { return {xx - o.xx, xy - o.xy, yy - o.yy}; }
};
PowerMatrix ToPowerMatrix(const Refraction& r);
// The sphero-cylinder of a power matrix (its eigen-decomposition), in the form
// with C >= 0 and phi in [0, 180); a sphere gets phi = 0.
Refraction FromPowerMatrix(const PowerMatrix& m);

// Hofstetter's mean amplitude of accommodation: 18.5 - 0.3 * age, at least 0.
double HofstetterAmplitude(double age_years);

// What focusing at a target does: the accommodation the circle of least
// confusion needs there (1/d - (S + C/2), may be negative or above the
// amplitude), what the eye can use (clamped to [0, amplitude]), and the
// defocus left at the target, 1/d - (S + C/2 + a) (diopters of spherical
// equivalent; > 0: the target is nearer than the eye can focus, < 0: farther).
struct AccommodationPlan {
  double target_D = 0;          // 1 / d
  double needed_D = 0;          // 1/d - (S + C/2), unclamped
  double accommodation_D = 0;   // used: clamp(needed, 0, amplitude)
  double amplitude_D = -1;      // < 0: unlimited
  double target_defocus_D = 0;  // needed - used
  bool reached() const { return std::abs(target_defocus_D) <= 1e-9; }
};
// `amplitude_D` < 0 means unlimited.
AccommodationPlan PlanAccommodation(const Refraction& r, double focus_m, double amplitude_D);
// The same for a target at dioptric distance `target_D` (> 0) as the eye
// sees it (through a worn lens: core/worn_lens.h's RenderDiopters).
AccommodationPlan PlanAccommodationAt(const Refraction& r, double target_D, double amplitude_D);
// PlanAccommodation(...).accommodation_D: clamp(1/focus - (S + C/2), 0, amplitude).
double AccommodationFor(const Refraction& r, double focus_m, double amplitude_D);

struct Eye {
  Refraction refraction;
  double pupil_mm = 4.0;
  double accommodation_D = 0.0;
  // Aberrations of radial order >= 3 in the wearer's view, stated over a
  // pupil at least this one's (null: none). Shared and immutable.
  std::shared_ptr<const HigherOrderWavefront> higher_order;
  double PowerAlongAxis() const { return refraction.sphere_D + accommodation_D; }
  double PowerAcrossAxis() const { return refraction.sphere_D + refraction.cylinder_D + accommodation_D; }
  bool operator==(const Eye&) const = default;
};

// Throws unless the eye is physical: finite values, pupil > 0, axis in [0, 180],
// accommodation >= 0, higher orders stated over a pupil no smaller than it.
void ValidateEye(const Eye& eye);

// A bound on how far (pixels) any ray of the eye lands from the pixel at the
// plane of dioptric distance D: f (r max(|D - P_axis|, |D - P_across|) + max
// |grad W|), r the pupil radius, W the higher orders.
double MaxRayOffsetPx(const Eye& eye, double diopters, double focal_px);

struct PupilRay {
  double px, py;  // start on the pupil, metres, display frame (x right, y up)
  double sx, sy;  // slope: lateral metres per metre of depth
};

// Rays for pupil points given in the axis frame on the unit disc (x' along phi),
// scaled to the pupil radius, eqs. 1-3: x'_d = -x'_s (S + a), y'_d = -y'_s (S + C + a),
// both rotated by phi into the display frame; with higher orders the slope
// also gets -grad W at the ray's pupil point (core/zernike.h).
std::vector<PupilRay> TraceEyeRays(const Eye& eye,
                                   const std::vector<std::pair<double, double>>& unit_disc_points);

struct CellOffset {
  int dx, dy;  // image columns right, rows down
};
// The ray's cell at the plane of dioptric distance D: round(f_px (p D + s)), y flipped.
// Rounding is half away from zero (std::lround), the same in every method.
CellOffset CellAt(const PupilRay& ray, double diopters, double focal_px);

}  // namespace lgtsim
