// Step 2 of the calibration (lens_calibration.h): the Ceres problem of
// LensMagnificationResidual per dot and channel, built and solved in robust
// passes, and its covariance into the magnifications' standard errors.
#include <ceres/ceres.h>

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "calibration/fit_steps.h"
#include "calibration/measurements.h"
#include "calibration/residuals.h"
#include "core/error.h"
#include "core/statistics.h"

namespace lgtsim::calibration::detail {

namespace {

// The inverse of RadialUndistortion (fixed point; kappa1 rho^2 is a few per cent).
cv::Point2d Distort(const RadialUndistortion& u, const double* kappa, const cv::Point2d& q) {
  cv::Point2d x = q;
  for (int i = 0; i < 6; ++i) {
    const double dx = x.x - u.px, dy = x.y - u.py, rho2 = (dx * dx + dy * dy) / u.r2;
    const double f = 1 + kappa[0] * rho2 + kappa[1] * rho2 * rho2;
    x = {u.px + (q.x - u.px) / f, u.py + (q.y - u.py) / f};
  }
  return x;
}

void SolveMagnification(const std::vector<DotPair>& pairs, const cv::Point2d& c, double axis_rad,
                        double axis_prior_rad, double kappa_prior, double sigma_px, bool robust,
                        MagnificationFit& fit, ceres::Problem* keep = nullptr) {
  ceres::Problem local;
  ceres::Problem& problem = keep ? *keep : local;
  for (const DotPair& p : pairs)
    for (int ch = 0; ch < 3; ++ch) {
      ceres::LossFunction* loss = robust
                                      ? static_cast<ceres::LossFunction*>(new ceres::HuberLoss(3 * sigma_px))
                                      : static_cast<ceres::LossFunction*>(new ceres::CauchyLoss(1.0));
      problem.AddResidualBlock(
          LensMagnificationResidual::Create(p.ref[ch].x, p.ref[ch].y, p.cap[ch].x, p.cap[ch].y, c.x, c.y,
                                            axis_rad, fit.undistort),
          loss, fit.pose, &fit.axis_offset, fit.m[ch], fit.kappa);
    }
  if (fit.fit_kappa)
    problem.AddResidualBlock(DistortionPriorResidual::Create(kappa_prior / sigma_px), nullptr, fit.kappa);
  else
    problem.SetParameterBlockConstant(fit.kappa);
  // The prior in px units (dphi sigma_px / sigma_phi), so that scaling the
  // covariance by sigma_px^2 leaves it the stated prior.
  problem.AddResidualBlock(AxisPriorResidual::Create(axis_prior_rad / sigma_px), nullptr, &fit.axis_offset);
  ceres::Solver::Summary summary;
  ceres::Solve(SolverOptions(), &problem, &summary);
  fit.converged = summary.termination_type == ceres::CONVERGENCE;
  fit.residuals.clear();
  for (const DotPair& p : pairs)
    for (int ch = 0; ch < 3; ++ch) {
      LensMagnificationResidual r(p.ref[ch].x, p.ref[ch].y, p.cap[ch].x, p.cap[ch].y, c.x, c.y, axis_rad,
                                  fit.undistort);
      double res[2];
      r(fit.pose, &fit.axis_offset, fit.m[ch], fit.kappa, res);
      fit.residuals.push_back(res[0]);
      fit.residuals.push_back(res[1]);
    }
}

// The fit's start: the matches' affine map read along and across the axis,
// and the shift it gives the optical centre.
MagnificationFit StartFromAffine(const cv::Matx23d& affine, double axis_rad, const cv::Point2d& c) {
  MagnificationFit fit;
  const cv::Vec2d u(std::cos(axis_rad), -std::sin(axis_rad)), w(std::sin(axis_rad), std::cos(axis_rad));
  const cv::Matx22d a(affine(0, 0), affine(0, 1), affine(1, 0), affine(1, 1));
  const double m_a = u.dot(a * u), m_p = w.dot(a * w);
  for (auto& m : fit.m) m[0] = m_a, m[1] = m_p;
  const cv::Matx22d lens_a =
      cv::Matx22d(m_a * u[0] * u[0] + m_p * w[0] * w[0], m_a * u[0] * u[1] + m_p * w[0] * w[1],
                  m_a * u[0] * u[1] + m_p * w[0] * w[1], m_a * u[1] * u[1] + m_p * w[1] * w[1]);
  const cv::Vec2d at_c = cv::Vec2d(Apply(affine, c).x - c.x, Apply(affine, c).y - c.y);
  const cv::Vec2d t = lens_a.inv() * at_c;
  fit.pose[0] = t[0], fit.pose[1] = t[1];
  return fit;
}

// A Cauchy pass, then Huber at three robust sigmas, then without the dots
// beyond five, that last one into `problem` (for the covariance). Returns the
// residuals' robust sigma.
double SolveMagnificationPasses(std::vector<DotPair>& pairs, const cv::Point2d& c, double axis_rad,
                                const CalibrationOptions& opt, MagnificationFit& fit,
                                ceres::Problem& problem) {
  const double prior = opt.axis_prior_deg * kDeg, kp = opt.distortion_prior;
  SolveMagnification(pairs, c, axis_rad, prior, kp, 0.1, false, fit);
  double sigma = std::max(1e-3, RobustSigma(fit.residuals));
  SolveMagnification(pairs, c, axis_rad, prior, kp, sigma, true, fit);
  sigma = std::max(1e-3, RobustSigma(fit.residuals));
  std::vector<DotPair> kept;
  for (size_t i = 0; i < pairs.size(); ++i) {
    bool ok = true;
    for (int k = 0; k < 6; ++k) ok = ok && std::abs(fit.residuals[6 * i + k]) <= 5 * sigma;
    if (ok) kept.push_back(pairs[i]);
  }
  if (static_cast<int>(kept.size()) >= opt.min_matched) pairs = std::move(kept);
  SolveMagnification(pairs, c, axis_rad, prior, kp, sigma, true, fit, &problem);
  return std::max(1e-3, RobustSigma(fit.residuals));
}

// Step 2's distortion: fitted about the image centre where no camera model
// undistorted the photographs.
void SetUpDistortion(MagnificationFit& fit, cv::Size size, const CalibrationOptions& opt) {
  fit.undistort = {(size.width - 1) / 2.0, (size.height - 1) / 2.0,
                   0.25 * (double(size.width) * size.width + double(size.height) * size.height)};
  fit.fit_kappa = opt.fit_distortion && !opt.camera;
  fit.kappa[0] = fit.kappa[1] = 0;
}

}  // namespace

// Where the fitted model puts reference pixel (x, y) of channel `ch` in the
// capture, both as photographed (distorted).
cv::Point2d MapToCapture(const MagnificationFit& fit, const cv::Point2d& c, double axis_rad, int ch, double x,
                         double y) {
  const LensMagnificationResidual model(0, 0, 0, 0, c.x, c.y, axis_rad, fit.undistort);
  double ux, uy, p[2];
  fit.undistort(x, y, fit.kappa, ux, uy);
  model.Map(fit.pose, &fit.axis_offset, fit.m[ch], ux, uy, p);
  return Distort(fit.undistort, fit.kappa, {p[0], p[1]});
}

// Step 2: the fit, refused when its rms residual shows another chart; its
// values and standard errors into `out`: statistical (the residuals' sigma,
// the distortion held), the distortion's share (fitted: the covariance with
// it free less that with it held; a camera model: its k1 tolerance) and the
// JPEG floors (each a part of Estimate::budget).
MagnificationFit FitMagnification(std::vector<DotPair>& pairs, const cv::Matx23d& affine,
                                  const cv::Point2d& c, double axis_rad, const std::array<double, 2>& power,
                                  cv::Size size, double focal_px, const CalibrationOptions& opt,
                                  LensCalibration& out) {
  MagnificationFit fit = StartFromAffine(affine, axis_rad, c);
  SetUpDistortion(fit, size, opt);
  ceres::Problem problem;
  const double sigma = SolveMagnificationPasses(pairs, c, axis_rad, opt, fit, problem);
  out.fiducials_matched = static_cast<int>(pairs.size());
  double ss = 0;
  for (double r : fit.residuals) ss += r * r;
  out.rms_residual_px = std::sqrt(2 * ss / fit.residuals.size());  // per dot, both coordinates
  Require(out.rms_residual_px <= opt.max_rms_px,
          "calibration: the capture does not fit the reference (rms residual " + Fmt(out.rms_residual_px) +
              " px over " + std::to_string(pairs.size()) + " fiducials, limit " + Fmt(opt.max_rms_px) +
              " px): is it a capture of the same chart?");
  // Residuals are smaller than the errors by the degrees of freedom the fit used (10 parameters, 11 with
  // kappa).
  const double n_res = static_cast<double>(fit.residuals.size());
  const double sigma_errors = sigma * std::sqrt(n_res / std::max(1.0, n_res - 10 - 2.0 * fit.fit_kappa));
  std::vector<std::pair<double*, int>> blocks = {
      {fit.pose, 3}, {&fit.axis_offset, 1}, {fit.m[0], 2}, {fit.m[1], 2}, {fit.m[2], 2}};
  std::vector<std::vector<double>> sd, held;
  if (fit.fit_kappa) blocks.push_back({fit.kappa, 2});
  bool cov_ok = BlockStd(problem, blocks, sigma_errors, sd);
  if (fit.fit_kappa && cov_ok) {
    problem.SetParameterBlockConstant(fit.kappa);
    blocks.pop_back();
    cov_ok = BlockStd(problem, blocks, sigma_errors, held);
  } else {
    held = sd;
  }
  if (!cov_ok) {
    out.warnings.push_back("the magnification covariance could not be computed (rank deficient)");
    sd.assign(6, std::vector<double>(3, kNaN)), held = sd;
  }
  out.converged = fit.converged && cov_ok;
  out.translation_px = {Estimate{fit.pose[0], held[0][0]}, Estimate{fit.pose[1], held[0][1]}};
  out.rotation_deg = {fit.pose[2] / kDeg, held[0][2] / kDeg};
  out.axis_offset_deg = {fit.axis_offset / kDeg, held[1][0] / kDeg};
  out.distortion = {fit.kappa[0], fit.fit_kappa ? sd[5][0] : 0.0, fit.fit_kappa};
  out.distortion_kappa2 = {fit.kappa[1], fit.fit_kappa ? sd[5][1] : 0.0, fit.fit_kappa};
  const double f2 = focal_px * focal_px / fit.undistort.r2;  // (f / R)^2
  out.distortion_k1 = focal_px > 0 ? -fit.kappa[0] * f2 : kNaN;
  out.distortion_k2 =
      focal_px > 0 ? 3 * out.distortion_k1 * out.distortion_k1 - fit.kappa[1] * f2 * f2 : kNaN;
  const auto floor = JpegMagnificationFloor(fit, power, pairs.size(), out.chart_distance_m, opt);
  for (int ch = 0; ch < 3; ++ch)
    for (int k = 0; k < 2; ++k) {
      Estimate& e = out.magnification[ch][k];
      e.value = fit.m[ch][k];
      e.budget = {};
      e.budget.statistical = held[2 + ch][k];
      e.budget.distortion =
          opt.camera
              ? CameraModelDistortionTerm(fit.m[ch][k], pairs, *opt.camera, opt.camera_k1_tolerance)
              : std::sqrt(std::max(0.0, sd[2 + ch][k] * sd[2 + ch][k] - held[2 + ch][k] * held[2 + ch][k]));
      e.budget.jpeg = floor[ch][k];
      e.std = e.budget.Total();
    }
  return fit;
}

}  // namespace lgtsim::calibration::detail
