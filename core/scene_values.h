// A scene from values held in memory, read as the loaders read files: the
// depth source's values through a DepthEncoding and a FocalSpec (MakeRgbd),
// sRGB-encoded integer colour decoded exactly as an 8- or 16-bit PNG is
// (DecodeIntegerColor); and what loading found out beside the scene
// (SceneNotes: the inverse map's fitted scale and shift, doubts about the
// depth's units), for the CLI's messages and sidecar and Python's warnings.
#pragma once
#include <opencv2/core.hpp>

#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "core/scene.h"

namespace lgtsim {

struct SceneNotes {
  // 1/Z[m] = scale * value + shift, when fitted through two anchors.
  std::optional<std::pair<double, double>> inverse_scale_shift;
  std::vector<std::string> warnings;  // e.g. a metric depth implausible for its units
};

// The scene from linear colour (CV_32FC3) and the depth source's values
// (CV_32FC1) as `encoding` says; `what` names the depth in messages. A metric
// map whose median lies beyond 1 km is kept with a warning naming its units
// (millimetres read as metres). `notes`, when given, receives the fit and
// the warnings.
RgbdScene MakeRgbd(cv::Mat color_linear, const cv::Mat& depth_values, DepthEncoding encoding,
                   const FocalSpec& focal, const SceneOptions& options, const std::string& what,
                   SceneNotes* notes = nullptr);

// LoadRgbd (core/scene.h) with its notes.
RgbdScene LoadRgbd(const RgbdFiles& files, const SceneOptions& options, SceneNotes* notes);

// sRGB-encoded integers (CV_8UC3 or CV_16UC3, what an 8/16-bit PNG holds) to
// linear CV_32FC3, exactly as ReadColor decodes such a file.
cv::Mat DecodeIntegerColor(const cv::Mat& encoded);

}  // namespace lgtsim
