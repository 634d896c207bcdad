// `lgtsim batch manifest.json`: many renders (scenes x eyes) in one process,
// so the libraries load once and each scene is read once (SceneCache).
// Resumable: a job is skipped only when its output's sidecar records the
// job's parameters and lgtsim version, the SHA-256 of every input as it is now
// and of the output itself (a changed eye, input or a truncated output is
// rendered again);
// every output is written atomically. One bad job is reported with its name
// and message, and the others still run.
//
// The manifest (JSON; relative paths are relative to the manifest's folder):
//   {
//     "output_dir": "out",                          // where outputs go [default: the manifest's folder]
//     "defaults": {"planes": 14, "gather": "footprint"},   // render options for every job
//     "scenes": {"moto": {"scene": "data/motorcycle", "depth-scale": 0.4},
//                "photo": {"color": "p.png", "depth": "p_depth.png", "depth-kind": "inverse",
//                          "depth-anchor": ["10,20,1.5", "300,200,4"], "hfov": 60}},
//     "eyes": {"myope1": {"sphere": 1}, "astig": {"rx": "-1 -1 x 20", "pupil": 5}},
//     "output": "{scene}_{eye}.png",                // every scene x every eye [this default]
//     "jobs": [{"scene": "moto", "eye": "astig", "output": "a.exr", "options": {"crop": "0,0,64,64"}}]
//   }
// Options are the render command's flags without the leading "--" (values:
// strings, numbers, true for a flag, an array for a flag given several
// times); a job's options override its eye's, which override its scene's,
// which override the defaults. With "jobs" only the listed jobs run (each
// names a scene and an eye, or gives its options itself); without, every
// scene x eye pair runs. Job names are "{scene}_{eye}" unless given.
#pragma once
#include <nlohmann/json.hpp>

#include <string>
#include <vector>

#include "app/render_job.h"

namespace lgtsim::cli {

struct BatchJob {
  std::string name;
  std::vector<std::string> args;  // the render command's flags, -o included: `lgtsim render ARGS` is this job
};

// The jobs of a manifest; `base_dir` resolves its relative paths. Throws Error
// naming the manifest's fault (unknown scene or eye, a job without an output,
// two jobs writing one file).
std::vector<BatchJob> ParseManifest(const nlohmann::json& manifest, const std::string& base_dir);
std::vector<BatchJob> ReadManifest(const std::string& path);

struct BatchJobResult {
  enum class Status { kDone, kSkipped, kFailed };
  std::string name, output;
  Status status = Status::kFailed;
  std::string message;  // why it failed
  double ms = 0;
};
const char* Name(BatchJobResult::Status status);

// Runs one job (its options parsed as `lgtsim render` parses them), unless
// its output and sidecar exist (the output's folder is created); never throws for the job's own faults: they
// come back as kFailed with the message.
BatchJobResult RunBatchJob(const BatchJob& job, SceneCache& cache);

}  // namespace lgtsim::cli
