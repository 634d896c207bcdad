// What the calibration's Ceres problems share (fit_steps.h): the solver's
// options, the covariance's standard deviations, the robust sigma, and the
// numbers in messages.
#include <ceres/ceres.h>

#include <algorithm>
#include <cmath>
#include <sstream>

#include "calibration/fit_steps.h"
#include "core/statistics.h"

namespace lgtsim::calibration::detail {

std::string Fmt(double v, int digits) {
  std::ostringstream s;
  s.precision(digits);
  s << v;
  return s.str();
}

// The chi-square distribution's 99.9 % point for k degrees of freedom
// (Wilson-Hilferty; within 1 % of the exact value from k = 1 up).
double ChiSquareQuantile999(int k) {
  const double z = 3.0902, a = 2.0 / (9.0 * k);
  return k * std::pow(1 - a + z * std::sqrt(a), 3);
}

// Standard deviations of the blocks' entries from ceres::Covariance, times `scale`.
bool BlockStd(ceres::Problem& problem, const std::vector<std::pair<double*, int>>& blocks, double scale,
              std::vector<std::vector<double>>& out) {
  ceres::Covariance::Options options;
  options.algorithm_type = ceres::DENSE_SVD;
  ceres::Covariance cov(options);
  std::vector<std::pair<const double*, const double*>> pairs;
  for (const auto& b : blocks) pairs.emplace_back(b.first, b.first);
  out.assign(blocks.size(), {});
  if (!cov.Compute(pairs, &problem)) return false;
  for (size_t i = 0; i < blocks.size(); ++i) {
    const int n = blocks[i].second;
    std::vector<double> c(n * n);
    cov.GetCovarianceBlock(blocks[i].first, blocks[i].first, c.data());
    for (int k = 0; k < n; ++k) out[i].push_back(scale * std::sqrt(std::max(0.0, c[k * n + k])));
  }
  return true;
}

ceres::Solver::Options SolverOptions() {
  ceres::Solver::Options o;
  o.linear_solver_type = ceres::DENSE_QR;
  o.max_num_iterations = 200;
  o.function_tolerance = 1e-14;
  o.parameter_tolerance = 1e-14;
  o.gradient_tolerance = 1e-16;
  return o;
}

// 1.4826 x median absolute deviation: sigma of the Gaussian core of `v`.
double RobustSigma(const std::vector<double>& v) {
  const double m = Median(v);
  std::vector<double> d;
  for (double x : v) d.push_back(std::abs(x - m));
  return 1.4826 * Median(d);
}
}  // namespace lgtsim::calibration::detail
