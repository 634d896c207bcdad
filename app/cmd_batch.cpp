// lgtsim batch: many renders from one manifest in one process (app/batch.h).
#include <chrono>
#include <cstdio>
#include <memory>

#include "app/batch.h"
#include "app/cli_options.h"
#include "app/commands.h"
#include "app/messages.h"
#include "core/error.h"
#include "core/timer.h"

namespace lgtsim::cli {

namespace {

// A shell-quoted word.
std::string Quoted(const std::string& s) {
  if (!s.empty() &&
      s.find_first_not_of("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789-_./,=+:") ==
          std::string::npos)
    return s;
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

struct BatchCommand {
  std::string manifest;
  bool list = false;
  int threads = 0;

  void Run() const {
    const std::vector<BatchJob> jobs = ReadManifest(manifest);
    if (list) {  // each job as the render command it is
      for (const BatchJob& j : jobs) {
        std::string line = "render";
        for (const std::string& a : j.args) line += " " + Quoted(a);
        std::printf("%s\n", line.c_str());
      }
      return;
    }
    const ThreadLimit limit(threads);
    SceneCache cache;
    const auto start = std::chrono::steady_clock::now();
    int done = 0, skipped = 0;
    std::vector<std::string> failed;
    for (size_t i = 0; i < jobs.size(); ++i) {
      const BatchJobResult r = RunBatchJob(jobs[i], cache);
      if (r.status == BatchJobResult::Status::kFailed) {
        failed.push_back(r.name);
        std::fprintf(stderr, "lgtsim: batch [%zu/%zu] %s: FAILED: %s\n", i + 1, jobs.size(), r.name.c_str(),
                     r.message.c_str());
        continue;
      }
      (r.status == BatchJobResult::Status::kDone ? done : skipped) += 1;
      Info("lgtsim: batch [%zu/%zu] %s: %s in %.0f ms -> %s%s%s\n", i + 1, jobs.size(), r.name.c_str(),
           Name(r.status), r.ms, r.output.c_str(), r.message.empty() ? "" : " (",
           r.message.empty() ? "" : (r.message + ")").c_str());
    }
    const double s = MsSince(start) / 1000;
    Info(
        "lgtsim: batch: %d done, %d skipped (already written), %zu failed, in %.2f s (%.2f jobs/s rendered); "
        "%d scenes loaded\n",
        done, skipped, failed.size(), s, s > 0 ? done / s : 0.0, cache.loads());
    if (!failed.empty()) {
      std::string names;
      for (const std::string& n : failed) names += (names.empty() ? "" : ", ") + n;
      throw RunTimeError("batch: " + std::to_string(failed.size()) + " of " + std::to_string(jobs.size()) +
                         " jobs failed (" + names +
                         "); the others are written, and a rerun redoes only the unfinished");
    }
  }
};

}  // namespace

void AddBatchCommand(CLI::App& app) {
  auto cmd = std::make_shared<BatchCommand>();
  CLI::App* sub = app.add_subcommand(
      "batch",
      "Render every job of a manifest (scenes x eyes, JSON; the README's `batch` entry and app/batch.h "
      "describe "
      "it) in one process: each scene is loaded once; a job whose output and sidecar exist is skipped "
      "(resumable); a failed job is reported and the others run; exit status 4 when any failed.");
  sub->add_option("manifest", cmd->manifest, "the manifest (JSON)")->required();
  sub->add_flag("--list", cmd->list, "print each job as its `lgtsim render` command line, and run nothing");
  AddThreadsOption(sub, cmd->threads);
  sub->callback([cmd] { cmd->Run(); });
}

}  // namespace lgtsim::cli
