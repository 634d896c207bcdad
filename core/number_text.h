// A number as messages print it: the stream's default form (six significant
// digits, "1e+20", "0.5"), so every refusal names a value the same way.
#pragma once
#include <sstream>
#include <string>

namespace lgtsim {

inline std::string NumberText(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

}  // namespace lgtsim
