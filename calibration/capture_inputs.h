// Inputs of the calibration that the photographs alone cannot show: the two
// shots' exposures (from the files' metadata, read with OpenImageIO) and the
// trial lens's tilt (given as "DEG[,AXIS]"). CalibrationOptions
// (lens_calibration.h) carries them; calibration/capture_checks.cpp uses
// them and checks what the images do show of them.
#pragma once
#include <optional>
#include <string>

namespace lgtsim::calibration {

// A shot's exposure as its metadata state it: exposure time (s), f-number,
// ISO speed (0: not stated; OpenImageIO's TIFF writer, for one, drops it).
// The recorded level of a given scene goes as t / N^2 x ISO: the capture's
// over the reference's is the factor an exposure change puts on every gain.
struct ExposureSettings {
  double time_s = 0, f_number = 0, iso = 0;
};

// The file's "ExposureTime" and "FNumber" (OpenImageIO's names for EXIF's
// tags), finite and positive, else none; and its ISO,
// "Exif:PhotographicSensitivity" (or "Exif:ISOSpeedRatings"), where stated.
// Throws an input Error (exit status 3) when the file cannot be opened.
std::optional<ExposureSettings> ReadExposureSettings(const std::string& path);

// The capture's light over the reference's, (t / N^2 x ISO) over the same,
// from both shots' metadata; the ISO taken as equal where neither states
// it. None where either lacks time or f-number, or only one states its ISO.
std::optional<double> ExposureRatio(const std::optional<ExposureSettings>& reference,
                                    const std::optional<ExposureSettings>& capture);

// A trial lens tilted by `deg` about the meridian at `axis_deg` (display
// convention; 0 = about the horizontal: pantoscopic tilt), core/spectacle_lens.h's TiltedLens.
struct LensTilt {
  double deg = 0, axis_deg = 0;
};

// "DEG" or "DEG,AXIS" (axis default 0), |DEG| < 60, AXIS in [0, 180];
// throws lgtsim::Error (usage) naming `text` otherwise.
LensTilt ParseLensTilt(const std::string& text);

}  // namespace lgtsim::calibration
