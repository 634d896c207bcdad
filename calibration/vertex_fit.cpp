// Step 3 of the calibration (lens_calibration.h): the vertex distance and
// the dispersion from the fitted magnifications, a Ceres problem of
// VertexMagnificationResidual per channel and observable meridian.
#include <ceres/ceres.h>

#include <algorithm>
#include <cmath>
#include <sstream>

#include "calibration/fit_steps.h"
#include "calibration/residuals.h"
#include "core/error.h"

namespace lgtsim::calibration::detail {

namespace {

// ---- Step 3: vertex distance and dispersion from the observable meridians ---------------

// A meridian with |P| below min_power_D says nothing on v: flagged, and
// checked for a magnification that contradicts a plano meridian.
void CheckMeridians(const std::array<double, 2>& power, const CalibrationOptions& opt, LensCalibration& out) {
  const char* meridian_name[2] = {"along the axis", "across the axis"};
  for (int k = 0; k < 2; ++k) {
    out.meridian_observable[k] = std::abs(power[k]) >= opt.min_power_D;
    const Estimate& g = out.magnification[1][k];
    if (!out.meridian_observable[k]) {
      out.warnings.push_back(std::string("the lens has power ") + Fmt(power[k]) + " D " + meridian_name[k] +
                             ": that meridian says nothing about the vertex distance or the dispersion");
      if (std::abs(power[0] - power[1]) < opt.min_scale_power_difference_D &&
          std::abs(g.value - 1) > 5 * g.std + 1e-3)
        out.warnings.push_back(std::string("magnification ") + Fmt(g.value, 6) + " " + meridian_name[k] +
                               " where the nominal lens is plano: is the nominal lens right?");
    }
  }
}

// A common-mode error dM of every magnification (the JPEG luma floor, the
// distortion's share) does not average down over the six magnifications as
// the independent parts do: carried to v whole, through the strongest
// observable meridian, dv = dM / |dM/dv|, dM/dv = M^2 P (1 - 2 v / d)
// (the derivative of 1 / (1 - v P (1 - v / d))).
double CommonModeToVertex(const std::array<double, 2>& power, const LensCalibration& out, double vertex,
                          const std::array<double, 2>& dm) {
  double dv = 0;
  bool any = false;
  for (int k = 0; k < 2; ++k) {
    if (!out.meridian_observable[k]) continue;
    const double m = out.magnification[1][k].value, d = out.chart_distance_m;
    const double slope = std::abs(m * m * power[k] * (std::isfinite(d) ? 1 - 2 * vertex / d : 1.0));
    const double here = dm[k] / slope;
    dv = any ? std::min(dv, here) : here;
    any = true;
  }
  return dv;
}

// Step 3's problem: one VertexMagnificationResidual per channel and meridian
// used, each with the standard error `sigma(ch, k)`; the camera scale free
// (scale_free) or under its stated prior. Returns the degrees of freedom.
template <typename Sigma>
int BuildVertexProblem(ceres::Problem& vp, const std::array<double, 2>& power, bool scale_free,
                       const CalibrationOptions& opt, const LensCalibration& out, Sigma sigma, double* vertex,
                       double* index, double* scale) {
  int n = 0;
  for (int ch = 0; ch < 3; ++ch)
    for (int k = 0; k < 2; ++k)
      if (out.meridian_observable[k] || scale_free) {
        vp.AddResidualBlock(
            VertexMagnificationResidual::Create(out.magnification[ch][k].value, std::max(sigma(ch, k), 1e-9),
                                                power[k], kLensIndexYellow, out.chart_distance_m),
            nullptr, vertex, &index[ch], scale);
        ++n;
      }
  vp.SetParameterBlockConstant(&index[1]);  // green is the reference wavelength
  if (!scale_free) {
    if (opt.camera_scale_tolerance > 0)
      vp.AddResidualBlock(CameraScalePriorResidual::Create(opt.camera_scale_tolerance), nullptr, scale);
    else
      vp.SetParameterBlockConstant(scale);
  }
  return n - (scale_free ? 4 : 3);
}

// Step 3's standard errors of v, mu_r, mu_b (and s): from the problem as it
// stands, then (a sphere's prior) with s held, then with the statistical
// parts of the magnifications alone; inflated by sqrt(chi2) when above 1.
// Fills the budgets' statistical, camera_scale and jpeg parts.
bool VertexBudget(ceres::Problem& vp, const std::array<double, 2>& power, bool scale_free,
                  const CalibrationOptions& opt, const LensCalibration& out, double inflate, double* vertex,
                  double* index, double* scale, std::array<ErrorBudget, 3>& budget, double& scale_std) {
  std::vector<std::pair<double*, int>> blocks = {{vertex, 1}, {&index[0], 1}, {&index[2], 1}};
  const bool prior = !scale_free && opt.camera_scale_tolerance > 0;
  std::vector<std::vector<double>> all, held, stat;
  if (scale_free || prior) blocks.push_back({scale, 1});
  if (!BlockStd(vp, blocks, inflate, all)) return false;
  scale_std = blocks.size() > 3 ? all[3][0] : 0.0;
  if (prior) {
    vp.SetParameterBlockConstant(scale);
    blocks.pop_back();
    if (!BlockStd(vp, blocks, inflate, held)) return false;
  } else {
    held = all;
  }
  ceres::Problem sp;  // the same point, the magnifications' statistical parts only
  double v = *vertex, mu[3] = {index[0], index[1], index[2]}, s = *scale;
  BuildVertexProblem(
      sp, power, scale_free, opt, out,
      [&](int ch, int k) { return out.magnification[ch][k].budget.statistical; }, &v, mu, &s);
  if (prior) sp.SetParameterBlockConstant(&s);
  std::vector<std::pair<double*, int>> sblocks = {{&v, 1}, {&mu[0], 1}, {&mu[2], 1}};
  if (scale_free) sblocks.push_back({&s, 1});
  if (!BlockStd(sp, sblocks, inflate, stat)) return false;
  for (int i = 0; i < 3; ++i) {
    budget[i].statistical = stat[i][0];
    budget[i].jpeg = std::sqrt(std::max(0.0, held[i][0] * held[i][0] - stat[i][0] * stat[i][0]));
    budget[i].camera_scale = std::sqrt(std::max(0.0, all[i][0] * all[i][0] - held[i][0] * held[i][0]));
  }
  return true;
}

}  // namespace

// Step 3: M_c = 1 / (1 - v P (mu_c - 1) / (mu_y - 1)) per channel and
// observable meridian, unknowns v, mu_r and mu_b (green fixed at mu_y).
void FitVertexAndDispersion(const TrialLens& lens, const CalibrationOptions& opt, LensCalibration& out) {
  const std::array<double, 2> power = {lens.PowerAlongAxis(), lens.PowerAcrossAxis()};
  CheckMeridians(power, opt, out);
  if (!out.meridian_observable[0] && !out.meridian_observable[1]) {
    out.vertex_distance_m = {kNaN, kNaN, false};
    for (auto& e : out.refractive_index) e = {kNaN, kNaN, false};
    for (auto& p : out.channel_power_D) p = {kNaN, kNaN};
    out.warnings.push_back(
        "the vertex distance and the dispersion are not observable: the lens has no power");
    return;
  }
  double vertex = lens.vertex_m, scale = 1;
  double index[3] = {kLensIndex[0], kLensIndexYellow, kLensIndex[2]};
  // The camera's scale change is told from the lens where the meridians'
  // powers differ (a cylinder: its plano meridian, or the ratio of the two,
  // fixes s); otherwise (a sphere) only s M is seen, and s takes its stated
  // tolerance, which then shows in v's standard error. The magnifications
  // enter with their independent parts (statistical, JPEG); the common-mode
  // ones are carried to v whole (CommonModeToVertex).
  const bool scale_free = std::abs(power[0] - power[1]) >= opt.min_scale_power_difference_D;
  ceres::Problem vp;
  const int dof = BuildVertexProblem(
      vp, power, scale_free, opt, out,
      [&](int ch, int k) {
        const ErrorBudget& b = out.magnification[ch][k].budget;
        return std::hypot(b.statistical, b.jpeg);
      },
      &vertex, index, &scale);
  ceres::Solver::Summary summary;
  ceres::Solve(SolverOptions(), &vp, &summary);
  const double chi2 = dof > 0 ? 2 * summary.final_cost / dof : 1.0;
  std::array<ErrorBudget, 3> budget{};  // v, mu_r, mu_b
  double scale_std = 0;
  const bool vcov = VertexBudget(vp, power, scale_free, opt, out, std::sqrt(std::max(1.0, chi2)), &vertex,
                                 index, &scale, budget, scale_std);
  if (!vcov)
    for (auto& b : budget) b.statistical = kNaN;
  out.converged = out.converged && summary.termination_type == ceres::CONVERGENCE && vcov;
  // The common-mode parts: JPEG's luma floor, the distortion's share (green's, both meridians).
  const std::array<double, 2> luma = {opt.jpeg_systematics ? opt.jpeg_magnification_sigma : 0.0,
                                      opt.jpeg_systematics ? opt.jpeg_magnification_sigma : 0.0};
  const std::array<double, 2> dist = {out.magnification[1][0].budget.distortion,
                                      out.magnification[1][1].budget.distortion};
  budget[0].jpeg = std::hypot(budget[0].jpeg, CommonModeToVertex(power, out, vertex, luma));
  budget[0].distortion = CommonModeToVertex(power, out, vertex, dist);
  // A sphere's camera scale is a bound, not a random error: v for a scale
  // within 1 -+ the tolerance is an interval, stated apart from the standard
  // error (the prior's share of the covariance, without the chi2 inflation).
  const double half = budget[0].camera_scale / std::sqrt(std::max(1.0, chi2));
  if (!scale_free) {
    out.vertex_interval_m = {vertex - half, vertex + half};
    budget[0].camera_scale = 0;
    // The indices move with v along the same ambiguity: their share is stated
    // beside them (index_scale_halfwidth), not in their standard errors.
    for (int i : {1, 2}) {
      out.index_scale_halfwidth[i == 1 ? 0 : 2] = budget[i].camera_scale / std::sqrt(std::max(1.0, chi2));
      budget[i].camera_scale = 0;
    }
  }
  out.vertex_distance_m = {vertex, budget[0].Total(), true, budget[0]};
  out.camera_scale = {scale, scale_std, scale_free};
  if (!scale_free)
    out.warnings.push_back(
        "the lens's magnification cannot be told from a change of the camera's scale between the shots (the "
        "lens has the same power in both meridians): for a camera scale within 1 +- " +
        Fmt(100 * opt.camera_scale_tolerance, 3) + " % (--camera-scale-tolerance) v lies in " +
        Fmt(out.vertex_interval_m[0] * 1000) + " .. " + Fmt(out.vertex_interval_m[1] * 1000) +
        " mm, apart from its standard error; a larger change (focus breathing when refocusing, zoom creep, "
        "the camera moved along its axis) moves v by " +
        Fmt(opt.camera_scale_tolerance > 0 ? half * 1000 * 1e-3 / opt.camera_scale_tolerance : 0.0, 3) +
        " mm per 0.1 %: lock focus and zoom and keep the camera still (docs/validation.md, \"Shooting your "
        "own "
        "captures\")");
  out.refractive_index = {Estimate{index[0], budget[1].Total(), true, budget[1]},
                          Estimate{kLensIndexYellow, 0},
                          Estimate{index[2], budget[2].Total(), true, budget[2]}};
  const double vsd0 = budget[0].Total(), idx_sd_r = budget[1].Total(), idx_sd_b = budget[2].Total();
  // Disagreement means a chi-square beyond its 0.1 % tail for n - 3 degrees
  // of freedom, with standard errors that carry the systematic budget.
  if (dof > 0 && 2 * summary.final_cost > ChiSquareQuantile999(dof))
    out.warnings.push_back(
        "the channels' magnifications disagree with one lens of one vertex distance (chi2 " +
        Fmt(2 * summary.final_cost) + " for " + std::to_string(dof) +
        " degrees of freedom, beyond its 0.1 % tail); standard errors inflated to match");
  // A lens magnifies: v near 0 is the reference given again, or a capture without the lens.
  Require(vertex >= kMinVertexM,
          "calibration: the capture shows no magnification of the nominal lens (fitted vertex distance " +
              Fmt(vertex * 1000) + " +- " + Fmt(vsd0 * 1000, 2) +
              " mm): is it the reference again, or a photograph taken without the lens?");
  if (!(vertex < 0.3))
    out.warnings.push_back("fitted vertex distance " + Fmt(vertex * 1000) +
                           " mm is implausible: check the nominal lens");
  for (int ch = 0; ch < 3; ++ch)
    for (int k = 0; k < 2; ++k) out.channel_power_D[ch][k] = ChromaticPower(power[k], index[ch]);
  // Lateral colour seen? Blue's index minus red's, against its standard error.
  const double spread = index[2] - index[0];
  out.dispersion_resolved = spread > 3 * std::hypot(idx_sd_r, idx_sd_b);
  if (!out.dispersion_resolved)
    out.warnings.push_back(
        "no lateral colour resolved (mu_b - mu_r = " + Fmt(spread, 3) + " +- " +
        Fmt(std::hypot(idx_sd_r, idx_sd_b), 2) +
        "): the lens is too weak for it, or the capture has none; the indices say no dispersion");
}

}  // namespace lgtsim::calibration::detail
