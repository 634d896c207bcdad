#include "core/pupil_model.h"

#include <cmath>
#include <cstdio>
#include <numbers>

#include "core/error.h"

namespace lgtsim {

double StanleyDaviesPupil(double F) {
  Require(std::isfinite(F) && F > 0, "the corneal flux density must be > 0 cd m^-2 deg^2");
  const double q = std::pow(F / 846.0, 0.41);
  return 7.75 - 5.75 * q / (q + 2.0);
}

double WatsonYellottPupil(const PupilLight& l) {
  Require(std::isfinite(l.luminance_cd_m2) && l.luminance_cd_m2 > 0,
          "the luminance must be > 0 cd/m^2, got " + std::to_string(l.luminance_cd_m2));
  Require(std::isfinite(l.field_diameter_deg) && l.field_diameter_deg > 0 && l.field_diameter_deg <= 360,
          "the adapting field diameter must be in (0, 360] degrees");
  Require(l.eyes == 1 || l.eyes == 2, "the adapting field is seen by 1 or 2 eyes");
  const double radius = l.field_diameter_deg / 2;
  const double area_deg2 = std::numbers::pi * radius * radius;
  const double monocular_effect = l.eyes == 2 ? 1.0 : 0.1;  // W&Y's M(e)
  const double d_sd = StanleyDaviesPupil(l.luminance_cd_m2 * area_deg2 * monocular_effect);
  if (!l.age_years) return d_sd;
  const double y = *l.age_years;
  Require(std::isfinite(y) && y >= 0 && y < 150, "age must be in [0, 150) years");
  return d_sd + (y - kWatsonYellottReferenceAge) * (0.02132 - 0.009562 * d_sd);
}

std::string PupilRangeWarning(double mm) {
  if (mm >= kPupilWarnLowMm && mm <= kPupilWarnHighMm) return {};
  char buf[200];
  std::snprintf(buf, sizeof buf,
                "pupil %.2f mm is outside the usual range of a human pupil (%.0f to %.0f mm)", mm,
                kPupilWarnLowMm, kPupilWarnHighMm);
  return buf;
}

}  // namespace lgtsim
