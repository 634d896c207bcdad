// Glasses or contact lenses worn by the simulated eye (`--wearing`,
// `--vertex-mm`). The lens is core/spectacle_lens.h's TrialLens (optical sign:
// a prescription states lens powers, + converges), its clinical axis turned
// into the wearer's display angle (core/eye.h, ISO 8429). What it does, per
// optics-model.md ("Eye") and the paper's appendix A, with the one
// implementation of eq. 5 in core/spectacle_lens.h:
//  - refraction: the lens adds its effective power at the eye, F / (1 - v F)
//    per principal meridian, as a power matrix, to the eye's error; the
//    residual is their sum (ResidualRefraction), so oblique combinations are
//    exact;
//  - nearer objects: a point at dioptric distance D from the eye (z = 1/D)
//    has vergence 1/(z - v) at the lens, 1/(z - v) - F after it, and the image
//    the eye looks at lies at D_e = D_l' / (1 + v D_l') from the eye. The
//    render keeps the residual's far point exact and moves each depth to
//    D_e + F / (1 - v F) (RenderDiopters), with F the lens's spherical
//    equivalent (the cylinder's share of this near-vergence term is second
//    order in v); at v = 0 this is D itself;
//  - the image: magnified by the spectacle magnification 1 / (1 - v F) along
//    each principal meridian about the centre of view (SceneThroughLens:
//    colour bilinear, depth nearest, the border replicated as in the
//    modelled lens capture).
#pragma once
#include <opencv2/core.hpp>

#include <string>

#include "core/eye.h"
#include "core/scene.h"
#include "core/spectacle_lens.h"

namespace lgtsim {

// A worn lens from a prescription as written ("SPH CYL x AXIS", clinical
// axis) at `vertex_m` (0 for a contact lens); transmission 1 (the simulated
// view is not dimmed). Throws on bad text or a lens whose focus lies at the eye.
TrialLens WornLensFromPrescription(const std::string& rx, double vertex_m);

// The lens's effective power at the eye as a power matrix (display frame).
PowerMatrix EffectivePowerMatrix(const TrialLens& lens);
// The eye's error with the lens on: ToPowerMatrix(eye) + EffectivePowerMatrix(lens).
Refraction ResidualRefraction(const Refraction& eye, const TrialLens& lens);
// The spectacle lens at `vertex_m` that fully corrects `eye` for far objects:
// per principal meridian F = -e / (1 - v e), axis as the eye's.
TrialLens FullCorrection(const Refraction& eye, double vertex_m);
// The worn lens written back as a prescription (clinical axis), for messages.
std::string PrescriptionText(const TrialLens& lens);

// Dioptric distance from the eye of the image, through a thin lens of power
// F_D at vertex_m, of a point at dioptric distance D_from_eye (> 0, beyond the lens).
double DioptersThroughLens(double D_from_eye, double F_D, double vertex_m);
// The depth (diopters) the render gives a point at D so that its defocus
// against the residual refraction is the one through the lens (see above).
double RenderDiopters(double D, const TrialLens& lens);

// The image map of the lens's spectacle magnification about the centre of an
// image of `size`: MagnificationMap(SpectacleMagnification(F, v) along phi and
// phi + 90) (core/spectacle_lens.h, the calibration's eq. 5).
cv::Matx23d WornLensMagnificationMap(const TrialLens& lens, cv::Size size);
// The scene as the eye sees it through the lens: magnified per meridian
// (MagnificationMap of SpectacleMagnification along phi and phi + 90) and with
// depths moved to RenderDiopters. Throws if a point lies at or before the lens.
RgbdScene SceneThroughLens(const RgbdScene& scene, const TrialLens& lens);

}  // namespace lgtsim
