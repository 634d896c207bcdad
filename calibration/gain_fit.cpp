// Step 4 of the calibration (lens_calibration.h): white cells clear of ink,
// compared between the shots where the fitted model maps them, the cells
// that disagree left out, and a ChannelGainResidual problem per channel.
#include <ceres/ceres.h>

#include <optional>
#include <utility>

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

// One white cell: its mean per channel in the reference and, where the
// fitted model maps it, in the capture, and its centre in each.
struct WhiteCell {
  std::array<double, 3> ref{}, cap{};
  cv::Point2d at_ref, at_cap;
};

// Each cell's mean in the reference and, bilinearly where the fitted model
// maps it, in the capture; cells that leave the capture are dropped.
std::vector<WhiteCell> WhiteCellMeans(const std::vector<cv::Rect>& cell_rects, const Images& im,
                                      const MagnificationFit& fit, const cv::Point2d& c, double axis_rad) {
  std::vector<WhiteCell> cells;
  for (const cv::Rect& cell : cell_rects) {
    WhiteCell w;
    bool inside = true;
    for (int ch = 0; ch < 3 && inside; ++ch) {
      for (int y = cell.y; y < cell.y + cell.height && inside; ++y)
        for (int x = cell.x; x < cell.x + cell.width; ++x) {
          const cv::Point2d at = MapToCapture(fit, c, axis_rad, ch, x, y);
          const double p[2] = {at.x, at.y};
          if (!InsideWithMargin(at, im.capture.size(), 1)) {
            inside = false;
            break;
          }
          const int ix = static_cast<int>(std::floor(p[0])), iy = static_cast<int>(std::floor(p[1]));
          const double fx = p[0] - ix, fy = p[1] - iy;
          const cv::Mat& q = im.cap_gain_ch[ch];
          w.cap[ch] += (1 - fy) * ((1 - fx) * q.at<float>(iy, ix) + fx * q.at<float>(iy, ix + 1)) +
                       fy * ((1 - fx) * q.at<float>(iy + 1, ix) + fx * q.at<float>(iy + 1, ix + 1));
          w.ref[ch] += im.ref_gain_ch[ch].at<float>(y, x);
        }
    }
    if (!inside) continue;
    for (int ch = 0; ch < 3; ++ch) w.ref[ch] /= cell.area(), w.cap[ch] /= cell.area();
    w.at_ref = {cell.x + (cell.width - 1) / 2.0, cell.y + (cell.height - 1) / 2.0};
    w.at_cap = MapToCapture(fit, c, axis_rad, 1, w.at_ref.x, w.at_ref.y);
    cells.push_back(w);
  }
  return cells;
}

// Robust gains: a cell whose capture / reference ratio is more than five
// robust sigmas (and 1 %: what a falloff field's misfit leaves) from the median in any channel is an
// occluder's or glare's, not the lens's: left out and counted.
std::array<std::vector<std::pair<double, double>>, 3> AgreeingCells(const std::vector<WhiteCell>& cells,
                                                                    int& rejected) {
  std::array<std::vector<double>, 3> ratio;
  for (const WhiteCell& w : cells)
    for (int ch = 0; ch < 3; ++ch) ratio[ch].push_back(w.cap[ch] / w.ref[ch]);
  std::array<double, 3> med{}, sigma{};
  for (int ch = 0; ch < 3; ++ch) med[ch] = Median(ratio[ch]), sigma[ch] = RobustSigma(ratio[ch]);
  std::array<std::vector<std::pair<double, double>>, 3> kept;
  rejected = 0;
  for (size_t i = 0; i < cells.size(); ++i) {
    bool agrees = true;
    for (int ch = 0; ch < 3; ++ch)
      agrees =
          agrees && std::abs(ratio[ch][i] - med[ch]) <= std::max(5 * sigma[ch], 0.01 * std::abs(med[ch]));
    if (!agrees) {
      ++rejected;
      continue;
    }
    for (int ch = 0; ch < 3; ++ch) kept[ch].emplace_back(cells[i].ref[ch], cells[i].cap[ch]);
  }
  return kept;
}

// One channel's gain: capture = gain x reference over the cells, Huber at
// three robust sigmas from the median ratio. Its budget: statistical (the
// cells' robust scatter), quantisation (each image's white, `quant` =
// {reference, capture} relative), JPEG (with jpeg_systematics: `jpeg_rel`,
// each image's from its quantisation tables, relative, where known; else
// half a level at each image's white level / sqrt(3)).
Estimate FitChannelGain(const std::vector<std::pair<double, double>>& cells, bool jpeg_systematics,
                        const std::array<double, 2>& quant,
                        const std::array<std::optional<double>, 2>& jpeg_rel, const ToneCurve& tone,
                        bool& converged) {
  std::vector<double> ratio;
  for (const auto& [r, q] : cells) ratio.push_back(q / r);
  double gain = Median(ratio);
  std::vector<double> res;
  for (const auto& [r, q] : cells) res.push_back(q - gain * r);
  const double s = std::max(1e-6, RobustSigma(res));
  ceres::Problem gp;
  for (const auto& [r, q] : cells)
    gp.AddResidualBlock(ChannelGainResidual::Create(r, q), new ceres::HuberLoss(3 * s), &gain);
  ceres::Solver::Summary summary;
  ceres::Solve(SolverOptions(), &gp, &summary);
  std::vector<std::vector<double>> gsd;
  const bool gcov = BlockStd(gp, {{&gain, 1}}, s, gsd);
  converged = converged && summary.termination_type == ceres::CONVERGENCE && gcov;
  double floor = 0, ref_white = 0;
  for (const auto& cell : cells) ref_white += cell.first;
  ref_white /= cells.size();
  if (jpeg_systematics) {
    const double fixed_ref = HalfLevelRelative(ref_white) / std::sqrt(3.0),
                 fixed_cap = HalfLevelRelative(gain * ref_white) / std::sqrt(3.0);
    floor = gain * std::hypot(jpeg_rel[0].value_or(fixed_ref), jpeg_rel[1].value_or(fixed_cap));
  }
  Estimate e{gain, 0, true};
  e.budget.statistical = gcov ? gsd[0][0] : kNaN;
  e.budget.quantisation = gain * std::hypot(quant[0], quant[1]);
  e.budget.jpeg = floor;
  e.budget.tone_curve = ToneCurveTerm(tone, gain, ref_white);
  e.std = e.budget.Total();
  return e;
}

// The white cells: the layout's patches (when it has them) and the bare
// chart paper around the ink, the paper cells that overlap a patch left out.
std::vector<cv::Rect> WhiteCellRects(const Images& im, const ReferenceDots& dots, const DotWindows& w,
                                     int margin, const CalibrationOptions& opt) {
  std::vector<cv::Rect> rects;
  if (opt.layout && !opt.layout->white_patches.empty())
    rects = LayoutWhiteCells(*opt.layout, dots.layout_to_ref, im.reference.size(), margin);
  const size_t patches = rects.size();
  for (const cv::Rect& r : PaperWhiteCells(im.ref_gray, w.r_dot, margin)) {
    bool overlaps = false;
    for (size_t i = 0; i < patches && !overlaps; ++i) overlaps = (r & rects[i]).area() > 0;
    if (!overlaps) rects.push_back(r);
  }
  return rects;
}

}  // namespace

// Step 4: white cells kept clear of ink by more than the blur, the camera's
// falloff field removed, the cells that disagree with the rest left out,
// then a gain per channel.
void FitGain(const Images& im, const ReferenceDots& dots, const DotWindows& w, const Blur& blur,
             const MagnificationFit& fit, const cv::Point2d& c, double axis_rad,
             const CalibrationOptions& opt, LensCalibration& out) {
  const int margin =
      static_cast<int>(std::ceil(1.5 * blur.capture_px / std::max(0.5, blur.sv[1]) + blur.reference_px + 3));
  const std::vector<cv::Rect> rects = WhiteCellRects(im, dots, w, margin, opt);
  const std::vector<WhiteCell> cells = WhiteCellMeans(rects, im, fit, c, axis_rad);
  const auto kept = AgreeingCells(cells, out.white_cells_rejected);
  out.white_cells = static_cast<int>(kept[0].size());
  constexpr int kMinCells = 5;
  if (out.white_cells_rejected > 0)
    out.warnings.push_back(
        std::to_string(out.white_cells_rejected) + " of " + std::to_string(cells.size()) +
        " white cells disagree with the rest (an occluder, glare or a shadow?): left out of the gain");
  if (out.white_cells < kMinCells || out.white_cells < 0.5 * cells.size()) {
    out.warnings.push_back("too few white cells agree (" + std::to_string(out.white_cells) + " of " +
                           std::to_string(cells.size()) + "): the gain is not observable");
    for (auto& g : out.gain) g = {kNaN, kNaN, false};
    return;
  }
  std::vector<cv::Rect> cap_rects;
  for (const WhiteCell& cell : cells)
    cap_rects.emplace_back(static_cast<int>(std::lround(cell.at_cap.x)) - kCell / 2,
                           static_cast<int>(std::lround(cell.at_cap.y)) - kCell / 2, kCell, kCell);
  const std::array<double, 3> q_ref = QuantisationRelative(im.ref_input, rects),
                              q_cap = QuantisationRelative(im.cap_input, cap_rects);
  std::array<std::optional<std::array<double, 3>>, 2> jpeg_rel;
  for (int i = 0; i < 2; ++i)
    if (opt.jpeg_quantisation[i])
      jpeg_rel[i] = JpegWhiteRelative(i == 0 ? im.ref_input : im.cap_input, i == 0 ? rects : cap_rects,
                                      *opt.jpeg_quantisation[i], im.tone);
  for (int ch = 0; ch < 3; ++ch) {
    std::array<std::optional<double>, 2> rel;
    for (int i = 0; i < 2; ++i)
      if (jpeg_rel[i]) rel[i] = (*jpeg_rel[i])[ch];
    out.gain[ch] =
        FitChannelGain(kept[ch], opt.jpeg_systematics, {q_ref[ch], q_cap[ch]}, rel, im.tone, out.converged);
  }
}

}  // namespace lgtsim::calibration::detail
