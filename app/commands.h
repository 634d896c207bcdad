// The lgtsim subcommands. Each Add*Command registers one subcommand, its
// options and its callback on the top-level CLI11 app; the callbacks throw
// lgtsim::Error on bad input, and main() turns that into a message and exit 2.
#pragma once
#include <CLI/CLI.hpp>

namespace lgtsim::cli {

void AddRenderCommand(CLI::App& app);
void AddPsfCommand(CLI::App& app);
void AddCalibrateCommand(CLI::App& app);
void AddTraceCommand(CLI::App& app);
void AddCompareCommand(CLI::App& app);
void AddTable2Command(CLI::App& app);
void AddChartCommand(CLI::App& app);
void AddCaptureCommand(CLI::App& app);
void AddBenchCommand(CLI::App& app);
void AddStudyCommand(CLI::App& app);
void AddBatchCommand(CLI::App& app);
void AddAnimateCommand(CLI::App& app);
void AddViewCommand(CLI::App& app);

}  // namespace lgtsim::cli
