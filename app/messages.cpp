#include "app/messages.h"

#include <atomic>
#include <cstdarg>
#include <cstdio>

namespace lgtsim::cli {

namespace {
std::atomic<bool> quiet{false}, warnings_on_stderr{true};
}

void SetQuiet(bool q) { quiet = q; }
bool Quiet() { return quiet; }
void SetWarningsOnStderr(bool on) { warnings_on_stderr = on; }
bool WarningsOnStderr() { return warnings_on_stderr; }

void Info(const char* format, ...) {
  if (quiet) return;
  va_list args;
  va_start(args, format);
  std::vfprintf(stderr, format, args);
  va_end(args);
}

}  // namespace lgtsim::cli
