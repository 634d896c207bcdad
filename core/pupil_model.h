// Pupil diameter from the light level: Watson & Yellott's unified formula
// (A. B. Watson and J. I. Yellott, "A unified formula for light-adapted pupil
// size", Journal of Vision 12(10):12, 2012, eq. 21). The corneal flux density
// F = L a M(e) (L luminance in cd/m^2, a the adapting field's area in deg^2,
// M(e) = 1 for two eyes, 0.1 for one) goes through Stanley & Davies' formula
//   D_SD = 7.75 - 5.75 (F/846)^0.41 / ((F/846)^0.41 + 2)   (mm),
// and the age y (years) shifts it about the reference age y0 = 28.58:
//   D_U = D_SD + (y - y0) (0.02132 - 0.009562 D_SD).
// The paper fitted the age term on 20 to 83 years; outside that range the
// formula is extrapolated (PupilModelNotes says so). Without an age the
// reference age is used (D_U = D_SD).
#pragma once
#include <optional>
#include <string>

namespace lgtsim {

struct PupilLight {
  double luminance_cd_m2 = 100;
  double field_diameter_deg = 60;  // the adapting field, a circle; W&Y's Fig. 16 uses 60 deg
  int eyes = 2;                    // 1 or 2 eyes see the field
  std::optional<double> age_years;
};

inline constexpr double kWatsonYellottReferenceAge = 28.58;

// Stanley & Davies (1995) in W&Y's form: corneal flux density F (cd m^-2 deg^2) -> mm.
double StanleyDaviesPupil(double corneal_flux);
// The unified formula; throws on a non-positive or non-finite luminance or
// field, eyes other than 1 or 2, or an age outside [0, 150).
double WatsonYellottPupil(const PupilLight& light);

// The physiological range lgtsim warns outside of, mm.
inline constexpr double kPupilWarnLowMm = 2.0, kPupilWarnHighMm = 8.0;
// A warning (no "lgtsim:" prefix) when a pupil diameter is outside 2-8 mm,
// else empty.
std::string PupilRangeWarning(double pupil_mm);

}  // namespace lgtsim
