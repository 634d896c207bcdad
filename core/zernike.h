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
#pragma once
#include <map>
#include <string>
#include <utility>

#include "core/eye.h"

namespace lgtsim {

// OSA/ANSI index <-> (n, m).
int OsaIndex(int n, int m);
std::pair<int, int> OsaOrders(int j);

struct ZernikeWavefront {
  double pupil_mm = 0;                   // diameter the coefficients are stated over
  std::map<int, double> coefficients_um; // by OSA index j
};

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

}  // namespace lgtsim
