// The eye's longitudinal chromatic aberration (`--lca`): Thibos, Ye, Zhang
// and Bradley's chromatic eye, "The chromatic eye: a new reduced-eye model of
// ocular chromatic aberration in humans", Applied Optics 31(19):3594-3600,
// 1992. Their reduced eye (a water-like medium behind one refracting surface)
// gives the chromatic difference of refraction
//   Rx(lambda) = p - q / (lambda - c)   (diopters, lambda in micrometres),
//   p = 1.68524, q = 0.63346, c = 0.21410,
// the spectacle refraction that focuses lambda (zero near 589 nm; blue needs
// minus power: the eye is myopic for short wavelengths).
//
// The eye's stated refraction holds at a reference wavelength, taken as
// 555 nm (the peak of the photopic luminosity function V(lambda), where a
// white-light refraction focuses); each colour channel renders with the eye's
// error shifted, in the paper's sign (+ = myopia), by
//   dS_c = -(Rx(lambda_c) - Rx(555 nm)) = q / (lambda_c - c) - q / (0.555 - c),
// at an effective wavelength per sRGB primary: its dominant wavelength
// against the D65 white, 611, 549 and 464 nm (CIE 1931 2-degree observer;
// computed with colour-science's dominant_wavelength). That gives
// dS = -0.262, +0.033, +0.677 D for R, G, B: 0.94 D from red to blue.
// Cylinder and axis are the same for every wavelength.
#pragma once
#include <array>

#include "core/eye.h"

namespace lgtsim {

inline constexpr double kThibosP = 1.68524, kThibosQ = 0.63346, kThibosC = 0.21410;  // D, D um, um
inline constexpr double kLcaReferenceWavelengthUm = 0.555;
inline constexpr std::array<double, 3> kSrgbEffectiveWavelengthUm = {0.611, 0.549, 0.464};  // R, G, B

// Thibos et al.'s Rx(lambda), diopters; throws unless lambda is in [0.38, 0.78] um.
double ChromaticDifferenceOfRefraction(double wavelength_um);
// dS at `wavelength_um` relative to the reference wavelength (paper sign).
double ChromaticDefocus(double wavelength_um);
// dS for the R, G and B channels.
std::array<double, 3> ChannelChromaticDefocus();
// The eye for channel `channel` (0 = R, 1 = G, 2 = B): sphere + dS_c.
Eye ChannelEye(const Eye& eye, int channel);

}  // namespace lgtsim
