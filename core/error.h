// lgtsim's one error convention (as OpenImageIO states its own once, atop
// imagebufalgo.h): every library function that meets bad input or a failed
// file operation throws lgtsim::Error with a message that names the problem
// and the offending value or path. Nothing returns error codes. Each Error
// carries a kind, which the lgtsim executable turns into its exit status
// (ExitStatus): a usage error (a bad flag or value, the default) exits 2, an
// input error (a missing, unreadable, truncated or malformed input file) 3, a
// run-time failure (a write that failed, a full disk) 4. main prints
// "lgtsim: <message>" on stderr; an output file is only ever written complete
// (see WriteImage), so a failed command leaves none behind.
#pragma once
#include <stdexcept>
#include <string>

namespace lgtsim {

enum class ErrorKind { kUsage, kInput, kRunTime };

class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& message, ErrorKind kind = ErrorKind::kUsage)
      : std::runtime_error(message), kind_(kind) {}
  ErrorKind kind() const noexcept { return kind_; }

 private:
  ErrorKind kind_;
};

// The exit status of each kind: 2 usage, 3 input, 4 run-time.
int ExitStatus(ErrorKind kind);

// An Error of kind input (a file that cannot be read or parsed) or run-time
// (a write that failed).
Error InputError(const std::string& message);
Error RunTimeError(const std::string& message);

// Returns f(); a usage Error that f throws comes back as an input error: for
// the parsing of a file whose content lgtsim refuses (a keyframe, manifest or
// layout file), where a bad value is the file's fault, not the command line's.
template <class F>
auto AsInputError(F&& f) -> decltype(f()) {
  try {
    return f();
  } catch (const Error& e) {
    if (e.kind() != ErrorKind::kUsage) throw;
    throw InputError(e.what());
  }
}

// Throws Error(message) (usage) when `condition` is false.
void Require(bool condition, const std::string& message);
// Throws InputError(message) when `condition` is false.
void RequireInput(bool condition, const std::string& message);

}  // namespace lgtsim
