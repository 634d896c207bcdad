#include "core/error.h"

namespace lgtsim {

int ExitStatus(ErrorKind kind) {
  switch (kind) {
    case ErrorKind::kInput: return 3;
    case ErrorKind::kRunTime: return 4;
    case ErrorKind::kUsage: break;
  }
  return 2;
}

Error InputError(const std::string& message) { return Error(message, ErrorKind::kInput); }

Error RunTimeError(const std::string& message) { return Error(message, ErrorKind::kRunTime); }

void Require(bool condition, const std::string& message) {
  if (!condition) throw Error(message);
}

void RequireInput(bool condition, const std::string& message) {
  if (!condition) throw InputError(message);
}

}  // namespace lgtsim
