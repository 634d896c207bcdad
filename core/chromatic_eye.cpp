#include "core/chromatic_eye.h"

#include <cmath>

#include "core/error.h"

namespace lgtsim {

double ChromaticDifferenceOfRefraction(double um) {
  Require(std::isfinite(um) && um >= 0.38 && um <= 0.78,
          "wavelength must be in the visible, 0.38 to 0.78 um");
  return kThibosP - kThibosQ / (um - kThibosC);
}

double ChromaticDefocus(double um) {
  return -(ChromaticDifferenceOfRefraction(um) - ChromaticDifferenceOfRefraction(kLcaReferenceWavelengthUm));
}

std::array<double, 3> ChannelChromaticDefocus() {
  std::array<double, 3> d{};
  for (int c = 0; c < 3; ++c) d[c] = ChromaticDefocus(kSrgbEffectiveWavelengthUm[c]);
  return d;
}

Eye ChannelEye(const Eye& eye, int channel) {
  Require(channel >= 0 && channel < 3, "colour channel must be 0, 1 or 2");
  Eye e = eye;
  e.refraction.sphere_D += ChromaticDefocus(kSrgbEffectiveWavelengthUm[channel]);
  return e;
}

}  // namespace lgtsim
