// Zernike wavefront coefficients as aberrometers report them (`--zernike
// FILE`): OSA/ANSI Z80.28 single index j = (n (n + 2) + m) / 2, radial order
// n, meridional frequency m (cos for m >= 0, sin for m < 0), unit-variance
// normalisation (Thibos, Applegate, Schwiegerling, Webb, "Standards for
// reporting the optical aberrations of eyes", 2002), coefficients in
// micrometres over a stated pupil diameter.
//
// Frames: the OSA frame is the eye seen by the examiner (x to the examiner's
// right, y up, angles counter-clockwise), the same as ISO 8429's; the wearer's
// view mirrors x, so a term's coefficient becomes (-1)^m c (cos) or
// -(-1)^|m| c (sin) there (ToWearersView; the map is its own inverse).
//
// Pupil rescaling: a smaller pupil of ratio eps = r_new / r_old samples the
// same wavefront; each azimuthal family's radial polynomials are expanded in
// monomials rho^k, scaled by eps^k and re-expanded (exact; Schwiegerling,
// "Scaling Zernike expansion coefficients to different pupil sizes", JOSA A
// 19:1937, 2002; e.g. c'(2,0) = eps^2 [c(2,0) - sqrt(15) (1 - eps^2) c(4,0)]
// up to fourth order). Only shrinking is defined (eps <= 1).
//
// Second order <-> refraction (power vectors, Thibos, Wheeler and Horner
// 1997; the minimum-RMS refraction of Thibos et al. 2004), r the pupil radius
// in mm and c in um, clinical sign (a spectacle Rx):
//   M = -4 sqrt(3) c(2,0) / r^2,  J0 = -2 sqrt(6) c(2,2) / r^2,
//   J45 = -2 sqrt(6) c(2,-2) / r^2,  C = -2 sqrt(J0^2 + J45^2),  S = M - C/2,
//   axis = atan2(J45, J0) / 2 (minus-cylinder form).
//
// Higher orders in the image (HigherOrderWavefront): the terms of radial
// order 1 (tilt, a shift of the whole image by f grad W, as the prism it is)
// and >= 3 as one polynomial in pupil x, y with its analytic gradient;
// each pupil ray's slope gets -grad W (core/eye.h's TraceEyeRays), the sign
// that makes c(2,0) > 0 a myope's rays (OSA: W > 0 where the wavefront
// leads). A point's image then lies at +f grad W on screen (x right, y up).
#pragma once
#include <array>
#include <map>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "core/eye.h"

namespace lgtsim {

// OSA/ANSI index <-> (n, m).
int OsaIndex(int n, int m);
std::pair<int, int> OsaOrders(int j);

// Reads "pupil_mm D" then lines "j c_um" ('#' starts a comment); throws with
// the file and line on anything else, a repeated j, or j > 65 (order 10).
ZernikeWavefront ReadZernikeFile(const std::string& path);

// The same wavefront over a pupil of `pupil_mm` <= the stated one.
ZernikeWavefront RescaleZernike(const ZernikeWavefront& w, double pupil_mm);
// The coefficients in the wearer's (display) frame from the OSA frame, or back.
ZernikeWavefront ToWearersView(const ZernikeWavefront& w);

// A clinical prescription (sph, cyl <= 0, axis in [0, 180), ISO 8429 frame)
// from the second-order terms, and the second-order terms of one.
struct SphereCylinder {
  double sphere_D = 0, cylinder_D = 0, axis_deg = 0;
};
SphereCylinder PrescriptionFromZernike(const ZernikeWavefront& w);
ZernikeWavefront ZernikeFromPrescription(const SphereCylinder& rx, double pupil_mm);

// RMS (um) of the terms of radial order >= 3.
double HigherOrderRms(const ZernikeWavefront& w);
// RMS (um) of the tilt terms (order 1).
double TiltRms(const ZernikeWavefront& w);
// Whether a term of order >= 3 is non-zero: its rays' Jacobian then varies
// across the pupil (tilt alone moves every ray alike).
bool HasOrderAboveTwo(const HigherOrderWavefront& w);

// The value of Z_j (unit-variance OSA normalisation) at polar (rho, theta).
double ZernikeValue(int j, double rho, double theta_rad);

// The terms of radial order 1 and >= 3 of a display-frame (wearer's view)
// wavefront, W(x, y) = sum c_j Z_j(x / R, y / R), R the radius it is stated
// over, expanded once into monomials u^p v^q (u = x / R): value and gradient
// are then exact polynomial evaluations. Piston (no effect on the image) and
// the second order (the Eye's Refraction) are left out. Immutable, so one object may serve many threads.
class HigherOrderWavefront {
 public:
  explicit HigherOrderWavefront(const ZernikeWavefront& display_frame);
  const ZernikeWavefront& zernike() const { return w_; }  // the kept terms (orders 1 and >= 3)
  double pupil_mm() const { return w_.pupil_mm; }
  bool empty() const { return w_.coefficients_um.empty(); }
  // W in metres at pupil point (x, y), metres, display frame.
  double WavefrontM(double x_m, double y_m) const;
  // (dW/dx, dW/dy), dimensionless (metres per metre).
  std::array<double, 2> Gradient(double x_m, double y_m) const;
  // The largest |grad W| over the stated pupil: the maximum over a polar
  // grid of 97 radii x 256 angles, plus 2 % (a bound for the PSF and border
  // sizes; the polynomial is smooth at that spacing).
  double MaxSlope() const { return max_slope_; }

 private:
  ZernikeWavefront w_;
  double radius_m_ = 0;
  std::vector<double> monomials_m_;  // [p * kSide + q]: coefficient of u^p v^q, metres
  double max_slope_ = 0;
};

// Named wavefronts (OSA frame, 6 mm pupil; docs/model-choices.md gives the
// sources): "young", the population-mean young eye (c(4,0) = +0.13 um, the
// only mean higher-order term that is not near zero: Thibos, Hong, Bradley &
// Cheng 2002; magnitude from Salmon & van de Pol 2006), and "keratoconus",
// vertical coma c(3,-1) = -2.0 um of an inferior cone. Higher orders only.
// Empty for any other name.
std::optional<ZernikeWavefront> ZernikePreset(const std::string& name);
// The presets' names, in the order above.
std::vector<std::string> ZernikePresetNames();

// The higher orders of a wavefront given in the OSA frame over the stated
// pupil, as the Eye takes them: rescaled to `pupil_mm`, mirrored into the
// wearer's view; null when no term of order 1 or >= 3 is non-zero.
std::shared_ptr<const HigherOrderWavefront> EyeHigherOrders(const ZernikeWavefront& osa_frame,
                                                            double pupil_mm);

}  // namespace lgtsim
