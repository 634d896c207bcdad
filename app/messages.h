// Progress and information lines on stderr ("lgtsim: 317 rays ...", "trace:
// 40/500 rows"), which --quiet silences. Warnings ("lgtsim: warning: ...")
// and errors are printed whatever --quiet says: they are not routine.
#pragma once

namespace lgtsim::cli {

// Silences Info (the top-level --quiet flag sets it before any command runs).
void SetQuiet(bool quiet);
bool Quiet();

// Warnings print on stderr unless a command hands them on itself (`lgtsim
// view` sends them to the page with each state: EyeNotes::warnings).
void SetWarningsOnStderr(bool on);
bool WarningsOnStderr();

// printf to stderr, unless --quiet.
[[gnu::format(printf, 1, 2)]] void Info(const char* format, ...);

}  // namespace lgtsim::cli
