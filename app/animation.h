// Paths through eye parameters for `lgtsim animate`. Each frame's eye is a
// list of the command line's eye flags (--sphere 1.25 --pupil 3 ...), parsed
// by the same AddEyeOptions as `render`, so frame k of a video is the
// `lgtsim render` of the scene with frame k's flags; numbers are written in
// their shortest round-trip text, which reads back as the same double. The
// paths: an accommodation sweep from the relaxed eye (far) to its amplitude
// (near), a focus pull between two distances (linear in diopters), a pupil
// change (linear in mm), and keyframes read from JSON (docs/animate.md).
#pragma once
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include <string>
#include <utility>
#include <vector>

#include "app/cli_options.h"

namespace lgtsim::cli {

// Eye flags as (flag, value) pairs, in order; a flag appears at most once.
using EyeFlags = std::vector<std::pair<std::string, std::string>>;

// The most frames one animation may have (a minute at 120 fps, some 2 min of
// rendering at 741x500 on 2 cores).
inline constexpr int kMaxFrames = 7200;

// `flags` with `flag` set to `value`: replaced where present, else appended.
EyeFlags WithFlag(EyeFlags flags, const std::string& flag, const std::string& value);
// Flags as the argument list `render` takes: {"--sphere", "1.5", ...}.
std::vector<std::string> FlagList(const EyeFlags& flags);
// The shortest decimal text that reads back as `v` (std::to_chars).
std::string ShortestText(double v);
// The eye options the flags give, checked as `render` checks them; an error
// names `where` (e.g. "frame 12").
EyeArgs ParseEyeFlags(const EyeFlags& flags, const std::string& where);
// The fraction of the path at frame k of n: k / (n - 1), 0 for one frame.
double PathFraction(int k, int n);

// Accommodation from 0 D (the relaxed eye, focused far) to `amplitude_D`
// (focused nearest), in even steps: --accommodation per frame.
std::vector<EyeFlags> AccommodationSweep(const EyeFlags& base, double amplitude_D, int frames);
// Focus from `from_m` to `to_m`, even steps in diopters (the accommodation a
// pull needs is linear in 1/d): --focus per frame; each frame's accommodation
// is then clamped to the amplitude as `render --focus` clamps it.
std::vector<EyeFlags> FocusPull(const EyeFlags& base, double from_m, double to_m, int frames);
// The pupil from `from_mm` to `to_mm` in even steps: --pupil per frame.
std::vector<EyeFlags> PupilChange(const EyeFlags& base, double from_mm, double to_mm, int frames);

// The frames of a keyframes document (docs/animate.md): {"keyframes": [K0,
// K1, ...]} or the bare list. K0 holds starting values; each later keyframe
// has "frames": N (whole, >= 1) or "seconds": T (N = round(T fps), >= 1),
// the frames from the previous keyframe to it, itself included, plus eye
// flag names without their dashes ("sphere", "vertex-mm" or "vertex_mm").
// Numbers are interpolated linearly from the previous value (the previous
// keyframe's, or the command line's); text ("rx", "wearing", "pupil":
// "auto") changes at the keyframe. `source` names the file in messages.
std::vector<EyeFlags> KeyframePath(const EyeFlags& base, const nlohmann::json& doc, double fps,
                                   const std::string& source);

// "A:B" as two finite numbers; `flag` names the option in messages.
std::pair<double, double> ParseNumberPair(const std::string& text, const std::string& flag);
// "X1,Y1:X2,Y2" as two pixels inside an image of `size`.
std::pair<cv::Point, cv::Point> ParsePixelPair(const std::string& text, cv::Size size,
                                               const std::string& flag);

}  // namespace lgtsim::cli
