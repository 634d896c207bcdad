// Provenance of every output of render, psf, trace and batch: a sidecar JSON
// next to it (out.png -> out.png.json) holding the command's options (the
// given ones, replayable, and every one with its default), the eye as
// simulated, the lgtsim version, timings and the SHA-256 of each input file;
// the image itself carries the same JSON where its format has room (EXR,
// TIFF and PNG metadata via OpenImageIO; JPEG only names the software). The
// output and its sidecar are both written to temporaries, then renamed into
// place, the sidecar last: a
// sidecar's presence means its output is complete (batch resumes by it).
// `lgtsim render --from-sidecar out.png.json -o again.png` replays the
// command, after checking that no input changed since.
#pragma once
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <opencv2/core.hpp>
#include "core/text_io.h"

#include <set>
#include <string>
#include <utility>
#include <vector>

#include "core/eye.h"
#include "core/text_io.h"

namespace lgtsim::cli {

struct EyeNotes;

// out.png -> out.png.json
std::string SidecarPath(const std::string& output);

// {"command": [NAME, flags and values as given, paths made absolute], "parameters":
// {every option: its value, or its default, numbers as JSON numbers}} of a parsed (sub)command;
// options in `not_replayed` (the outputs) are left out of "command".
nlohmann::json CommandJson(const CLI::App& app, const std::string& name,
                           const std::set<std::string>& not_replayed);

// [{"flag", "path" (absolute), "bytes", "sha256"}] of the given (flag, path) inputs that are files;
// a Middlebury folder (--scene) by the three files its loader reads.
nlohmann::json InputsJson(const std::vector<std::pair<std::string, std::string>>& inputs);

// The eye as simulated: refraction (paper sign), pupil, accommodation, worn lens, warnings.
nlohmann::json EyeJson(const Eye& eye, const EyeNotes& notes);

// Beside each input's absolute "path", its "path_from_sidecar": relative to
// the folder of the sidecar at `sidecar_path` (a folder moved with its inputs).
void AddRelativePaths(nlohmann::json& sidecar, const std::string& sidecar_path);

// A sidecar's common fields: version, time of writing, and `fields` merged in.
nlohmann::json Sidecar(nlohmann::json fields);

// Writes `image` to `path` with the sidecar's JSON in its metadata, and the
// sidecar to SidecarPath(path) (unless `write_sidecar` is false), both atomically.
void WriteImageWithSidecar(const std::string& path, const cv::Mat& image, bool encode_srgb,
                           const nlohmann::json& sidecar, bool write_sidecar = true);
// The same, written but not yet in place: commit the files in their order
// (the sidecar last) once every output of the command is written.
std::vector<PendingFile> WriteImageWithSidecarPending(const std::string& path, const cv::Mat& image,
                                                      bool encode_srgb, const nlohmann::json& sidecar,
                                                      bool write_sidecar = true);

// The command line with `--from-sidecar FILE` replaced by the sidecar's
// command (its flags placed after the subcommand's name, before the ones
// given here); refuses a sidecar of another command, or whose input files
// changed (their SHA-256) since it was written. argv without the flag is
// returned unchanged.
std::vector<std::string> ExpandFromSidecar(const std::vector<std::string>& argv);

// --from-sidecar's entry in --help, and --no-sidecar.
void AddSidecarOptions(CLI::App* app, std::string& from_sidecar, bool& no_sidecar);

}  // namespace lgtsim::cli
