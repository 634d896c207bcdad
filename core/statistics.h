// Order statistics shared by the library and the commands (the calibration's
// robust fits, the benchmark's timings): one definition of the median.
#pragma once
#include <algorithm>
#include <limits>
#include <vector>

namespace lgtsim {

// The median of `values`: the middle value, or the mean of the two middle
// values for an even count; NaN for none.
inline double Median(std::vector<double> values) {
  const size_t n = values.size();
  if (n == 0) return std::numeric_limits<double>::quiet_NaN();
  const auto mid = values.begin() + n / 2;
  std::nth_element(values.begin(), mid, values.end());
  if (n % 2) return *mid;
  return 0.5 * (*std::max_element(values.begin(), mid) + *mid);
}

}  // namespace lgtsim
