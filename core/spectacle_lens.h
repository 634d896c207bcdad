// A spectacle or trial lens in front of an eye or a camera: the one home of
// the lens optics that the render (glasses on the simulated eye), the
// modelled lens capture (validate/capture.h), the calibration
// (calibration/lens_calibration.h) and Table 2 (experiments/table2.h) share.
//
// A thin lens of power F (diopters) at vertex distance v (metres) in front of
// the eye's (camera's) entrance pupil, per principal meridian
// (optics-model.md, "Eye" and "Lens captures"; the paper's appendix A):
//   spectacle magnification  M = 1 / (1 - v F)     (appendix A eq. 5)
//   effective power at the eye  F_e = F / (1 - v F) = F M
//   chromatic power          F_c = F (mu_c - 1) / (mu_y - 1)
// with the crown-glass indices mu_c of the paper (700 / 510 / 440 nm) and the
// reference index mu_y. For oblique sphero-cylinders, add thin-lens power
// matrices after the per-meridian step.
//
// A TrialLens is (S, C, phi) in the optical sign (+ converges and magnifies;
// such a lens before a camera focused on the chart makes it myopic by the
// same amount), phi in degrees counter-clockwise from the horizontal as
// displayed: power S along phi, S + C along phi + 90. The magnification map
// turns those meridians' magnifications into the 2x3 affine map of image
// pixels (x right, y down) about the optical centre.
//
// Only lgtsim_core and OpenCV's core: no renderer, no fit. Errors throw
// lgtsim::Error.
#pragma once
#include <opencv2/core.hpp>

#include <array>
#include <cmath>
#include <limits>
#include <string>

namespace lgtsim {

// Refractive indices of the trial lens (crown glass), paper appendix A:
// mu_c for the red, green and blue channels (700, 510, 440 nm) ...
inline constexpr std::array<double, 3> kLensIndex = {1.4998, 1.5085, 1.5152};
// ... and mu_y, the index at which a lens's nominal power is stated (green's).
inline constexpr double kLensIndexYellow = 1.5085;

// The magnification of a thin lens of power `power_D` (D) at `vertex_m` (m)
// in front of the pupil, in one meridian, for an object (the chart) at
// `object_distance_m` from the pupil: the angle the object's image subtends
// at the pupil through the lens over the angle without it,
//   M = 1 / (1 - v F (1 - v / d)).
// Derivation (thin lens, paraxial, distances from the pupil, vergences in D):
// the object, height h, lies d - v before the lens, vergence L = -1 / (d - v);
// behind the lens L' = L + F, and the lens images it with height h L / L' at
// -1 / L' from the lens, i.e. v - 1 / L' from the pupil. The angle is
// h L / L' / (v - 1 / L') = h L / (v L' - 1) against h / d without the lens:
// M = d L / (v L' - 1) = d / (d - v F (d - v)) = 1 / (1 - v F (1 - v / d)).
// For d -> infinity it is appendix A's eq. 5, 1 / (1 - v F), which a chart at
// d metres misses by a factor (1 - v / d) on v F: fitting eq. 5 to a chart at
// d gives v short by about v^2 / d (0.42 mm at 54 mm and 7 m). A template so
// that Ceres' automatic differentiation (calibration/residuals.h) runs
// through the same expression; plain doubles give a double. d must be > v;
// infinity gives eq. 5 exactly.
template <typename Power, typename Vertex>
auto SpectacleMagnification(const Power& power_D, const Vertex& vertex_m, double object_distance_m) {
  const double inverse_distance = std::isfinite(object_distance_m) ? 1.0 / object_distance_m : 0.0;
  return 1.0 / (1.0 - vertex_m * power_D * (1.0 - vertex_m * inverse_distance));
}

// Appendix A eq. 5: the distant-object magnification 1 / (1 - v F), the
// above with d = infinity.
template <typename Power, typename Vertex>
auto SpectacleMagnification(const Power& power_D, const Vertex& vertex_m) {
  return SpectacleMagnification(power_D, vertex_m, std::numeric_limits<double>::infinity());
}

// The vertex distance for which a lens of power `power_D` (D, nonzero)
// magnifies an object at `object_distance_m` by `magnification`: the smaller
// root of (F / d) v^2 - F v + (1 - 1 / M) = 0, v = 2 q / F / (1 + sqrt(1 -
// 4 q / (F d))), q = 1 - 1 / M (q / F at d = infinity). NaN when no real root.
double VertexFromMagnification(double magnification, double power_D, double object_distance_m);

// The power the lens adds at the eye (or camera) behind it, in one meridian:
// F / (1 - v F), i.e. F times its spectacle magnification.
template <typename Power, typename Vertex>
auto EffectivePower(const Power& power_D, const Vertex& vertex_m) {
  return power_D * SpectacleMagnification(power_D, vertex_m);
}

// A power stated at mu_y, at a wavelength where the glass has index `index`:
// F (mu - 1) / (mu_y - 1) (the paper's chromatic power).
template <typename Power, typename Index>
auto ChromaticPower(const Power& power_D, const Index& index, double index_yellow = kLensIndexYellow) {
  return power_D * ((index - 1.0) / (index_yellow - 1.0));
}

struct TrialLens {
  double sphere_D = 0;         // S: power along the axis meridian phi
  double cylinder_D = 0;       // C: extra power along phi + 90
  double axis_deg = 0;         // phi, 0..180
  double vertex_m = 0.054;     // v: Table 2's setup
  double transmission = 0.92;  // fraction of the light through (reflection and absorption lost)
  double PowerAlongAxis() const { return sphere_D; }
  double PowerAcrossAxis() const { return sphere_D + cylinder_D; }
};
// Throws unless the lens is physical: finite powers, axis in [0, 180],
// v in [0, 1) m, transmission in (0, 1], and 1 - v F > 0 in both meridians.
void ValidateTrialLens(const TrialLens& lens);

// Parses a trial lens "S C AXIS" ("S C x AXIS", "S, C @ AXIS", or a lone "S")
// in diopters and degrees, with the default vertex distance and
// transmission; throws on anything else or an axis outside [0, 180].
TrialLens ParseTrialLens(const std::string& text);

// Three numbers "SPH CYL x AXIS" as written on a prescription or a trial
// lens ('x', 'X', '@' and ',' separate like spaces; a lone sphere has C = 0
// and axis 0), finite. `what` names the thing in the error ("prescription",
// "trial lens"), `form` the expected spelling. The one parser behind
// ParseTrialLens and core/eye.h's ParsePrescription.
struct SphereCylinderAxis {
  double sphere_D = 0, cylinder_D = 0, axis_deg = 0;
};
SphereCylinderAxis ParseSphereCylinderAxis(const std::string& text, const std::string& what,
                                           const std::string& form);

// A trial lens tilted by `tilt_deg` about the meridian at `tilt_axis_deg`
// (display convention; pantoscopic tilt: about the horizontal, 0): the thin
// lens's oblique-incidence powers (Martin's formulas). A sphere S becomes
//   S' = S (1 + sin^2 t / (2 n)) along the tilt axis and S' (1 + tan^2 t)
// across it (an induced cylinder C = S' tan^2 t, axis the tilt axis); a
// sphero-cylinder's power matrix in the (tilt axis, across) frame is scaled
// by 1 + sin^2 t / (2 n) and stretched by sec t across the tilt axis (each
// side of the matrix: D P D, D = diag(1, sec t)), which is Martin's for a
// sphere, and read back as (S, C, phi) with C of the nominal's sign (a
// sphere: phi the tilt axis). Its magnification follows from these powers
// per meridian (SpectacleMagnification). `index` is the glass's at the
// reference wavelength. Vertex distance and transmission are kept.
TrialLens TiltedLens(const TrialLens& lens, double tilt_deg, double tilt_axis_deg,
                     double index = kLensIndexYellow);

// What a lens does to the image behind it (appendix A), nominal (mu_y) and
// per colour channel (R, G, B). `chromatic` false: every channel nominal.
struct LensOptics {
  double mag_axis = 1, mag_across = 1;                               // M along phi and phi + 90 (mu_y)
  std::array<double, 3> mag_axis_c{1, 1, 1}, mag_across_c{1, 1, 1};  // M_c = 1 / (1 - v F_c): lateral colour
  std::array<double, 3> power_axis_D{}, power_across_D{};            // effective chromatic powers F_c M
  double nominal_axis_D = 0, nominal_across_D = 0;                   // effective powers F M (mu_y)
};
// Validates `lens` (ValidateTrialLens) first. `object_distance_m`: the
// chart's distance from the pupil, in the magnifications (infinity: eq. 5);
// the effective powers stay F M with eq. 5's M, the appendix's defocus.
LensOptics LensOpticsFor(const TrialLens& lens, bool chromatic,
                         double object_distance_m = std::numeric_limits<double>::infinity());

// The 2x3 affine map image pixel -> magnified image pixel of a lens that
// magnifies by `mag_axis` along the meridian at `axis_deg` and by
// `mag_across` across it, about `centre`: x -> c + A (x - c),
// A = M_axis u u^T + M_across w w^T, u = (cos phi, -sin phi), w = (sin phi, cos phi).
cv::Matx23d MagnificationMap(double mag_axis, double mag_across, double axis_deg, const cv::Point2d& centre);
// The same about the centre of an image of `size` ((W - 1) / 2, (H - 1) / 2).
cv::Matx23d MagnificationMap(double mag_axis, double mag_across, double axis_deg, cv::Size size);

}  // namespace lgtsim
