// Writing the validation's text outputs (JSON, CSV, Markdown) the way
// WriteImage writes images: to a temporary file beside the target, renamed
// into place, so a failed command never leaves a partial file. Also the one
// JSON form of an ImageComparison that `compare --json`, `capture` and
// `table2` share. JSON has no infinity: an infinite PSNR is written as the
// string "inf" (and read back as +infinity by JsonToDouble).
#pragma once
#include <nlohmann/json.hpp>

#include <string>

#include "validate/metrics.h"

namespace lgtsim {

// Throws unless the folder of `path` exists (the file itself may not).
void RequireWritableTextPath(const std::string& path);
// Writes `text` atomically; throws Error on failure.
void WriteTextFile(const std::string& path, const std::string& text);
// Reads a whole text file; throws Error when it cannot.
std::string ReadTextFile(const std::string& path);
// Parses a JSON file; throws Error naming the file on a syntax error.
nlohmann::json ReadJsonFile(const std::string& path);

// A double as JSON: finite values as numbers, +-infinity as "inf" / "-inf".
nlohmann::json JsonNumber(double v);
// The inverse: a number, or "inf" / "-inf".
double JsonToDouble(const nlohmann::json& j);

// {"ssim", "psnr", "mse", "ssim_per_channel": [r, g, b], "psnr_per_channel": [r, g, b]}.
nlohmann::json ComparisonJson(const ImageComparison& r);

}  // namespace lgtsim
