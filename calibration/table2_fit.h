// The calibration as table2's CorrectionsFitter (validate/table2.h): for each
// row, CalibrateCapture on the row's reference and capture with the chart's
// layout (fiducials, white patches), and CorrectionsJson's corrections
// (fitted geometry of green, gain per channel, axis with its fitted offset,
// effective powers S M per meridian and, where the lateral colour was
// resolved, per channel from the fitted refractive indices, with each
// channel's own fitted map for the CA simulation).
//
// The calibration links validate for this; validate does not link the
// calibration (table2 takes the fitter as a callback, Table2Options::fitter).
#pragma once
#include "calibration/lens_calibration.h"
#include "validate/table2.h"

namespace lgtsim::calibration {

// `base` supplies the options other than the layout, the vertex distance
// that starts the alignment (the row's nominal one) and the JPEG systematics
// (from FitInput::jpeg), which each row sets.
lgtsim::CorrectionsFitter Table2Fitter(CalibrationOptions base = {});

}  // namespace lgtsim::calibration
