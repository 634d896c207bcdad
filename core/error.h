// lgtsim's one error convention (as OpenImageIO states its own once, atop
// imagebufalgo.h): every library function that meets bad input or a failed
// file operation throws lgtsim::Error with a message that names the problem
// and the offending value or path. Nothing returns error codes. The lgtsim
// executable catches Error in main, prints "lgtsim: <message>" on stderr and
// exits with status 2; an output file is only ever written complete
// (see WriteImage), so a failed command leaves none behind.
#pragma once
#include <stdexcept>
#include <string>

namespace lgtsim {

class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& message) : std::runtime_error(message) {}
};

// Throws Error(message) when `condition` is false.
void Require(bool condition, const std::string& message);

}  // namespace lgtsim
