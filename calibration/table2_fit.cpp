#include "calibration/table2_fit.h"

#include "core/error.h"
#include "validate/chart.h"
#include "validate/metrics.h"

namespace lgtsim::calibration {

lgtsim::CorrectionsFitter Table2Fitter(CalibrationOptions base) {
  return [base](const lgtsim::FitInput& in) {
    CalibrationOptions o = base;
    o.layout = in.layout;
    o.jpeg_systematics = in.jpeg;
    const LensCalibration c = CalibrateCapture(lgtsim::DecodeEightBit(in.reference8),
                                               lgtsim::DecodeEightBit(in.capture8), in.lens, o);
    lgtsim::FittedCorrections f;
    f.corrections = lgtsim::CorrectionsFromJson(CorrectionsJson(c));
    lgtsim::FitSummary& s = f.fit;
    if (c.vertex_distance_m.observable) {
      s.vertex_m = c.vertex_distance_m.value;
      s.vertex_std_m = c.vertex_distance_m.std;
    }
    for (int ch = 0; ch < 3; ++ch) {
      if (c.gain[ch].observable) s.gain_std[ch] = c.gain[ch].std;
      if (c.refractive_index[ch].observable) {
        s.refractive_index[ch] = c.refractive_index[ch].value;
        s.refractive_index_std[ch] = c.refractive_index[ch].std;
      }
    }
    s.dispersion_resolved = c.dispersion_resolved;
    s.rms_residual_px = c.rms_residual_px;
    s.warnings = c.warnings;
    s.details = ToJson(c);
    Require(c.converged, "calibration did not converge (" + std::to_string(c.warnings.size()) + " warnings" +
                             (c.warnings.empty() ? "" : ": " + c.warnings.back()) + ")");
    return f;
  };
}

}  // namespace lgtsim::calibration
