// Wall-clock timing for the measurements the commands print.
#pragma once
#include <chrono>

namespace lgtsim {

// Milliseconds elapsed since `start` (steady clock).
inline double MsSince(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
}

}  // namespace lgtsim
