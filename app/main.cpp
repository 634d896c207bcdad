// lgtsim: simulate how an eye with myopia, hyperopia or astigmatism sees an
// RGB-D scene, with light-gathering trees (and the methods it is measured
// against). A thin layer of subcommands over the libraries.
//
// Every failure, the command line's included, ends the same way: a message
// "lgtsim: ..." on stderr that names the problem, and an exit status that
// says its kind (kExitStatuses, printed by --help): 2 usage, 3 input, 4 run-time.
#include <CLI/CLI.hpp>

#include <csignal>
#include <cstdio>
#include <exception>
#include <new>
#include <string>

#include "app/commands.h"
#include "app/messages.h"
#include "app/provenance.h"
#include "core/error.h"
#include "core/text_io.h"
#include "core/version.h"

namespace {

// The message for a command-line error: an unknown command, option or
// argument explains a failure better than what CLI11 met first (a missing
// required option, or "a subcommand is required").
std::string UsageMessage(CLI::App& app, const CLI::ParseError& e) {
  std::string names;
  for (const CLI::App* sub : app.get_subcommands({})) names += (names.empty() ? "" : ", ") + sub->get_name();
  const std::vector<CLI::App*> chosen = app.get_subcommands();
  if (chosen.empty()) {
    const std::vector<std::string> left = app.remaining();
    if (!left.empty() && !left.front().empty() && left.front()[0] != '-')
      return "unknown command '" + left.front() + "' (commands: " + names + ")";
    if (!left.empty()) return "unknown option '" + left.front() + "'; give a command first (" + names + ")";
    if (dynamic_cast<const CLI::RequiredError*>(&e))
      return "a command is required: " + names + " (lgtsim --help)";
  }
  for (CLI::App* sub : chosen) {
    // What the command did not take falls through to the top level (--quiet).
    std::vector<std::string> left = sub->remaining();
    if (left.empty()) left = app.remaining();
    if (!left.empty())
      return sub->get_name() + ": unknown option or extra argument '" + left.front() + "' (lgtsim " +
             sub->get_name() + " --help lists the options)";
  }
  const std::string where = chosen.empty() ? "" : chosen.front()->get_name() + ": ";
  return where + e.what();
}

// What --help says of the exit statuses (README "Exit status" says the same).
constexpr const char* kExitStatuses =
    "Exit status: 0 success; 2 usage error (an unknown flag, a bad or out-of-range value, a run refused as "
    "too long, an output that names an input); 3 input error (an input file missing, unreadable, "
    "truncated or malformed, or holding values lgtsim refuses); 4 run-time failure (a write that failed, "
    "a full disk, out of memory). A signal ends it with 128 + the signal's number, leaving no partial "
    "output.\n";

}  // namespace

int main(int argc, char** argv) {
  // A write past the file-size limit then fails with EFBIG, and the error path
  // removes the temporary output, instead of the signal killing the process.
  std::signal(SIGXFSZ, SIG_IGN);
  // SIGINT / SIGTERM / SIGHUP mid-write remove the hidden temporary output.
  lgtsim::RemoveTemporariesOnSignal();
  CLI::App app{
      "lgtsim: real-time simulation of accommodation and low-order aberrations of the eye with "
      "light-gathering trees (Cunha Lima et al.). Distances in metres, powers in diopters, the pupil in mm, "
      "angles in degrees."};
  app.require_subcommand(1);
  app.footer(kExitStatuses);
  app.set_version_flag("--version", std::string("lgtsim ") + lgtsim::Version(), "print the version and exit");
  // --quiet before or after the command's name: the commands fall through to it.
  app.fallthrough();
  app.add_flag_callback(
      "--quiet,-q", [] { lgtsim::cli::SetQuiet(true); },
      "no progress or information lines on stderr (warnings and errors still print)");
  lgtsim::cli::AddRenderCommand(app);
  lgtsim::cli::AddPsfCommand(app);
  lgtsim::cli::AddCalibrateCommand(app);
  lgtsim::cli::AddTraceCommand(app);
  lgtsim::cli::AddCompareCommand(app);
  lgtsim::cli::AddTable2Command(app);
  lgtsim::cli::AddChartCommand(app);
  lgtsim::cli::AddCaptureCommand(app);
  lgtsim::cli::AddBenchCommand(app);
  lgtsim::cli::AddStudyCommand(app);
  lgtsim::cli::AddBatchCommand(app);
  lgtsim::cli::AddAnimateCommand(app);
  lgtsim::cli::AddViewCommand(app);
  try {
    // --from-sidecar FILE stands for the command the sidecar recorded.
    const std::vector<std::string> expanded = lgtsim::cli::ExpandFromSidecar({argv, argv + argc});
    std::vector<std::string> reversed(expanded.rbegin(), expanded.rend() - 1);  // CLI11 takes them reversed
    app.parse(reversed);
  } catch (const CLI::ParseError& e) {
    if (e.get_exit_code() == 0) return app.exit(e);  // --help, --version
    std::fprintf(stderr, "lgtsim: %s\n", UsageMessage(app, e).c_str());
    return 2;
  } catch (const lgtsim::Error& e) {
    std::fprintf(stderr, "lgtsim: %s\n", e.what());
    return lgtsim::ExitStatus(e.kind());
  } catch (const std::bad_alloc&) {
    std::fprintf(stderr, "lgtsim: out of memory\n");
    return lgtsim::ExitStatus(lgtsim::ErrorKind::kRunTime);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "lgtsim: error: %s\n", e.what());
    return lgtsim::ExitStatus(lgtsim::ErrorKind::kRunTime);
  }
  return 0;
}
