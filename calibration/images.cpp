// Step 0 of the calibration (lens_calibration.h): the photographs as every
// later step sees them. JPEG colour rounding undone (for the fringes, not the
// gain), the camera model's distortion undone, the tone curve from the step
// wedge applied, and the camera's falloff divided out.
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "calibration/fit_steps.h"
#include "calibration/measurements.h"
#include "core/error.h"
#include "core/image.h"
#include "core/statistics.h"

namespace lgtsim::calibration::detail {

namespace {

// A libjpeg-decoded image inverts for all but ~0.1 % of its pixels (clipped ones).
constexpr double kMinUndoneFraction = 0.9;

// A layout rectangle [x, x + w) x [y, y + h) in the reference's pixels, whole pixels inside it.
cv::Rect LayoutRectInReference(const cv::Rect2d& r, const cv::Matx23d& layout_to_ref, cv::Size size) {
  const cv::Point2d a = Apply(layout_to_ref, r.tl()), b = Apply(layout_to_ref, r.br());
  const cv::Rect box(cv::Point(static_cast<int>(std::ceil(std::min(a.x, b.x))),
                               static_cast<int>(std::ceil(std::min(a.y, b.y)))),
                     cv::Point(static_cast<int>(std::floor(std::max(a.x, b.x))),
                               static_cast<int>(std::floor(std::max(a.y, b.y)))));
  return box & cv::Rect(0, 0, size.width, size.height);
}

// Vignetting (and any other falloff fixed to the camera): a smooth field F
// over the frame, 1, u, w, u^2, u w, w^2 and (u^2 + w^2)^2 in coordinates
// normalised by the half-diagonal about the centre, fitted by least squares
// to the reference's white cells (patches and bare chart paper), refitted
// without the cells beyond four robust sigmas. Both photographs are taken
// with the same camera, so a cell at x in the reference and x' in the
// capture is compared as (capture / F(x')) / (reference / F(x)). With fewer
// than kMinFieldCells cells the field is flat. (Uneven lighting of the chart
// moves with the chart, not the camera: the field absorbs it too, which is
// right for the reference and off by L(x) / L(x') for the capture; a chart
// lit evenly to a few per cent keeps that under the gain's tolerance.)

struct FalloffField {
  cv::Point2d centre;
  double scale = 1;
  std::array<double, kFieldTerms> coef{1, 0, 0, 0, 0, 0, 0, 0};
  bool fitted = false;
  static std::array<double, kFieldTerms> Terms(double u, double w) {
    const double r2 = u * u + w * w;
    return {1, u, w, u * u, u * w, w * w, r2 * r2, r2 * r2 * r2};
  }
  double At(const cv::Point2d& p) const {
    const auto t = Terms((p.x - centre.x) / scale, (p.y - centre.y) / scale);
    double f = 0;
    for (int i = 0; i < kFieldTerms; ++i) f += coef[i] * t[i];
    return f;
  }
};

constexpr int kMinFieldCells = 20;

struct LevelSample {
  cv::Point2d at;
  double level = 0;
};

// `terms`: the first that many of FalloffField::Terms (fewer: the vignetting budget term).
FalloffField FitFalloffField(const std::vector<LevelSample>& cells, cv::Size size, int terms = kFieldTerms) {
  FalloffField f;
  f.centre = {(size.width - 1) / 2.0, (size.height - 1) / 2.0};
  f.scale = 0.5 * std::hypot(size.width, size.height);
  const FalloffField flat = f;
  if (static_cast<int>(cells.size()) < kMinFieldCells) return flat;
  std::vector<bool> use(cells.size(), true);
  for (int pass = 0; pass < 3; ++pass) {
    cv::Mat a(0, terms, CV_64F), b(0, 1, CV_64F);
    for (size_t i = 0; i < cells.size(); ++i) {
      if (!use[i]) continue;
      auto t =
          FalloffField::Terms((cells[i].at.x - f.centre.x) / f.scale, (cells[i].at.y - f.centre.y) / f.scale);
      a.push_back(cv::Mat(1, terms, CV_64F, t.data()).clone());
      b.push_back(cells[i].level);
    }
    if (a.rows < kMinFieldCells) return flat;
    cv::Mat sol;
    if (!cv::solve(a, b, sol, cv::DECOMP_SVD)) return flat;
    for (int i = 0; i < terms; ++i) f.coef[i] = sol.at<double>(i);
    std::vector<double> res(cells.size());
    for (size_t i = 0; i < cells.size(); ++i) res[i] = cells[i].level - f.At(cells[i].at);
    const double sigma = std::max(1e-6, RobustSigma(res));
    for (size_t i = 0; i < cells.size(); ++i) use[i] = std::abs(res[i]) <= 4 * sigma;
  }
  f.fitted = f.At(f.centre) > 0;
  return f.fitted ? f : flat;
}

}  // namespace

cv::Mat Gray(const cv::Mat& rgb) {
  cv::Mat g;
  cv::transform(rgb, g, cv::Matx13f(1.f / 3, 1.f / 3, 1.f / 3));
  return g;
}

// JPEG inputs: the decoder's rounded colour conversion undone (jpeg_colour.h)
// where it can be inverted for nearly every pixel, else left with a warning.
Images PrepareImages(const cv::Mat& reference_in, const cv::Mat& capture_in, const CalibrationOptions& opt,
                     LensCalibration& out) {
  Images im;
  im.reference = reference_in, im.capture = capture_in;
  im.ref_input = reference_in, im.cap_input = capture_in;
  if (opt.jpeg_systematics && opt.undo_jpeg_colour) {
    const JpegColourResult r = UndoJpegColourRounding(reference_in), q = UndoJpegColourRounding(capture_in);
    out.jpeg_colour_undone = {r.undone_fraction, q.undone_fraction};
    if (r.undone_fraction >= kMinUndoneFraction && q.undone_fraction >= kMinUndoneFraction) {
      im.reference = r.linear, im.capture = q.linear;
    } else {
      out.warnings.push_back(
          "the images do not decode like libjpeg's JPEGs (colour rounding invertible for " +
          Fmt(100 * r.undone_fraction, 3) + " % / " + Fmt(100 * q.undone_fraction, 3) +
          " % of the pixels): their colour rounding was left as it is, and the dispersion may be "
          "biased by it");
      out.jpeg_colour_undone = {0, 0};
    }
  }
  const bool undone = im.reference.data != reference_in.data;
  if (opt.camera) {  // the camera's distortion undone (camera_optics.h), after the JPEG colour rounding
    im.reference = Undistort(im.reference, *opt.camera), im.capture = Undistort(im.capture, *opt.camera);
    out.undistorted = true;
  }
  im.ref_gray = Gray(im.reference), im.cap_gray = Gray(im.capture);
  cv::split(im.reference, im.ref_ch);
  cv::split(im.capture, im.cap_ch);
  // The gain comes from the images as decoded: undoing the colour rounding
  // is for the fringes (jpeg_colour.h); on flat white it would only swap one
  // rounding of the chroma for another, and the gain's JPEG floor covers that.
  // (Split into fresh vectors: cv::split writes into Mats of the right size.)
  if (!undone) {
    im.ref_gain_ch = im.ref_ch, im.cap_gain_ch = im.cap_ch;
  } else {
    cv::split(opt.camera ? Undistort(reference_in, *opt.camera) : reference_in, im.ref_gain_ch);
    cv::split(opt.camera ? Undistort(capture_in, *opt.camera) : capture_in, im.cap_gain_ch);
  }
  return im;
}

// The layout's white patches in the reference, shrunk by what ink margin
// the layout does not already keep, split evenly into cells of at most kCell px.
std::vector<cv::Rect> LayoutWhiteCells(const ChartLayout& layout, const cv::Matx23d& layout_to_ref,
                                       cv::Size size, int margin) {
  std::vector<cv::Rect> cells;
  const int shrink = std::max(0, margin - static_cast<int>(std::floor(layout.margin_px)));
  for (const WhitePatch& p : layout.white_patches) {
    const cv::Rect2d r(p.x, p.y, p.w, p.h);  // pixels [x, x + w) x [y, y + h)
    const cv::Point2d a = Apply(layout_to_ref, r.tl()), b = Apply(layout_to_ref, r.br());
    cv::Rect box(cv::Point(static_cast<int>(std::ceil(std::min(a.x, b.x))) + shrink,
                           static_cast<int>(std::ceil(std::min(a.y, b.y))) + shrink),
                 cv::Point(static_cast<int>(std::floor(std::max(a.x, b.x))) - shrink,
                           static_cast<int>(std::floor(std::max(a.y, b.y))) - shrink));
    box &= cv::Rect(0, 0, size.width, size.height);
    if (box.width < 2 || box.height < 2) continue;
    const int nx = (box.width + kCell - 1) / kCell, ny = (box.height + kCell - 1) / kCell;
    for (int iy = 0; iy < ny; ++iy)
      for (int ix = 0; ix < nx; ++ix)
        cells.emplace_back(cv::Point(box.x + ix * box.width / nx, box.y + iy * box.height / ny),
                           cv::Point(box.x + (ix + 1) * box.width / nx, box.y + (iy + 1) * box.height / ny));
  }
  return cells;
}

// Bare paper (no layout): within 15 % of the local white, on paper (not a
// darker frame), more than `margin` from any ink; cells of kCell x kCell px
// wholly on it.
std::vector<cv::Rect> PaperWhiteCells(const cv::Mat& ref_gray, double r_dot, int margin) {
  const int k = 2 * static_cast<int>(std::ceil(3 * r_dot)) + 1;
  cv::Mat local_white;
  cv::dilate(ref_gray, local_white, cv::getStructuringElement(cv::MORPH_RECT, {k, k}));
  std::vector<double> whites;
  for (int y = 0; y < local_white.rows; y += 9)
    for (int x = 0; x < local_white.cols; x += 9) whites.push_back(local_white.at<float>(y, x));
  std::sort(whites.begin(), whites.end());
  const double paper = whites[static_cast<size_t>(0.99 * (whites.size() - 1))];
  cv::Mat white_mask(ref_gray.size(), CV_8UC1, cv::Scalar(0));
  for (int y = 0; y < ref_gray.rows; ++y)
    for (int x = 0; x < ref_gray.cols; ++x)
      if (ref_gray.at<float>(y, x) > 0.85 * local_white.at<float>(y, x) &&
          local_white.at<float>(y, x) > 0.5 * paper)
        white_mask.at<uint8_t>(y, x) = 255;
  // Outside the frame counts as ink: the capture may show what lies beyond the reference's edge.
  cv::erode(white_mask, white_mask,
            cv::getStructuringElement(cv::MORPH_ELLIPSE, {2 * margin + 1, 2 * margin + 1}), {-1, -1}, 1,
            cv::BORDER_CONSTANT, cv::Scalar(0));
  std::vector<cv::Rect> cells;
  for (int y0 = 0; y0 + kCell <= ref_gray.rows; y0 += kCell)
    for (int x0 = 0; x0 + kCell <= ref_gray.cols; x0 += kCell)
      if (cv::countNonZero(white_mask(cv::Rect(x0, y0, kCell, kCell))) == kCell * kCell)
        cells.emplace_back(x0, y0, kCell, kCell);
  return cells;
}

// 0c. The camera's tone curve from the chart's grey step wedge (the layout's
// grey_steps), in the reference, which sees it untouched: each step's mean
// (its middle half) against the paper just above and below it (bands a
// quarter of a step high, a quarter step clear of it) gives u(d_step) / u(d_paper) = the
// step's reflectance, per channel (the white balance multiplies both); with
// log u = g1 L + g2 L^2 (L = log d) each is one linear equation in (g1, g2),
// solved by least squares (sRGB data give 1, 0). Both photographs are then
// mapped by u, so the gain sees linear light. Refused (left as it is, with a
// warning) when the curve is not increasing over the wedge's range.
void FitToneCurve(Images& im, const ReferenceDots& dots, const CalibrationOptions& opt,
                  LensCalibration& out) {
  // Linear input has no tone curve: fitting one would only add the steps' noise to the gains.
  if (opt.linear_input || !opt.layout || opt.layout->grey_steps.size() < 3) return;
  cv::Mat a(0, 2, CV_64F), b(0, 1, CV_64F);
  double lo = 0, hi = -1e9;
  for (const GreyStep& g : opt.layout->grey_steps) {
    const cv::Rect step = LayoutRectInReference({g.x + g.w / 4.0, g.y + g.h / 4.0, g.w / 2.0, g.h / 2.0},
                                                dots.layout_to_ref, im.reference.size());
    const cv::Rect above = LayoutRectInReference({g.x + g.w / 4.0, g.y - 0.5 * g.h, g.w / 2.0, 0.25 * g.h},
                                                 dots.layout_to_ref, im.reference.size());
    const cv::Rect below = LayoutRectInReference({g.x + g.w / 4.0, g.y + 1.25 * g.h, g.w / 2.0, 0.25 * g.h},
                                                 dots.layout_to_ref, im.reference.size());
    if (step.area() < 4 || above.area() < 4 || below.area() < 4) continue;
    const cv::Scalar ds = cv::mean(im.reference(step)), da = cv::mean(im.reference(above)),
                     db = cv::mean(im.reference(below));
    for (int ch = 0; ch < 3; ++ch) {
      if (!(ds[ch] > 1e-4 && da[ch] > ds[ch] && db[ch] > ds[ch])) continue;
      // The paper's level at the step: the bands either side, geometric mean
      // (a falloff's gradient across the step cancels).
      const double ls = std::log(ds[ch]), lp = 0.5 * (std::log(da[ch]) + std::log(db[ch]));
      a.push_back(cv::Mat(cv::Matx12d(ls - lp, ls * ls - lp * lp)));
      b.push_back(std::log(g.reflectance / opt.layout->white));
      lo = std::min(lo, ls), hi = std::max(hi, lp);
    }
  }
  if (a.rows < 6) {
    out.warnings.push_back(
        "the chart's step wedge could not be measured in the reference: the tone curve is taken as sRGB");
    return;
  }
  cv::Mat g, a3(a.rows, 3, CV_64F), g3;
  cv::solve(a, b, g, cv::DECOMP_SVD);
  for (int i = 0; i < a.rows; ++i) {  // (L_s^3 - L_p^3) from the two columns: L^3 = L (L^2)
    const double d1 = a.at<double>(i, 0), d2 = a.at<double>(i, 1);
    // L_s - L_p = d1, L_s^2 - L_p^2 = d2 = d1 (L_s + L_p): L_s + L_p = d2 / d1.
    const double sum = d2 / d1, ls = 0.5 * (sum + d1), lp = 0.5 * (sum - d1);
    a3.at<double>(i, 0) = d1, a3.at<double>(i, 1) = d2, a3.at<double>(i, 2) = ls * ls * ls - lp * lp * lp;
  }
  cv::solve(a3, b, g3, cv::DECOMP_SVD);
  ToneCurve t;
  t.cubic = {g3.at<double>(0), g3.at<double>(1), g3.at<double>(2)};
  t.g1 = g.at<double>(0), t.g2 = g.at<double>(1), t.lo = lo - 1, t.hi = hi + 1;
  const cv::Mat res = a * g - b;
  const double s2 = res.dot(res) / std::max(1, a.rows - 2);
  cv::Mat cov = (a.t() * a).inv(cv::DECOMP_SVD) * s2;
  t.cov = cv::Matx22d(cov.at<double>(0, 0), cov.at<double>(0, 1), cov.at<double>(1, 0), cov.at<double>(1, 1));
  if (!(t.g1 + 2 * t.g2 * t.lo > 0 && t.g1 + 2 * t.g2 * t.hi > 0)) {
    out.warnings.push_back("the tone curve fitted to the step wedge is not increasing: left as sRGB");
    return;
  }
  t.fitted = true;
  out.tone_curve = {t.g1, t.g2};
  out.tone_curve_fitted = true;
  out.tone_curve_rms = std::sqrt(s2);
  im.tone = t;
  const bool shared = im.ref_gain_ch[0].data == im.ref_ch[0].data;
  im.reference = t.Apply(im.reference), im.capture = t.Apply(im.capture);
  im.ref_gray = Gray(im.reference), im.cap_gray = Gray(im.capture);
  cv::split(im.reference, im.ref_ch);
  cv::split(im.capture, im.cap_ch);
  if (shared) {
    im.ref_gain_ch = im.ref_ch, im.cap_gain_ch = im.cap_ch;
  } else {
    for (auto* v : {&im.ref_gain_ch, &im.cap_gain_ch})
      for (cv::Mat& m : *v) m = t.Apply(m);
  }
}

// 0b. The camera's falloff (vignetting): the field fitted to the reference's
// white cells (bare paper and patches, kept a dot's radius from ink), both
// photographs divided by it, so that the dots' contrast and background are
// even over the frame (the centroids' ring median then sees no ramp) and a white cell compares with itself
// wherever the lens moves it.
void FlattenFalloff(Images& im, const ReferenceDots& dots, const DotWindows& w, const CalibrationOptions& opt,
                    LensCalibration& out, int terms) {
  std::vector<cv::Rect> rects;
  const int margin = static_cast<int>(std::ceil(w.r_dot)) + 3;
  if (opt.layout && !opt.layout->white_patches.empty())
    rects = LayoutWhiteCells(*opt.layout, dots.layout_to_ref, im.reference.size(), margin);
  for (const cv::Rect& r : PaperWhiteCells(im.ref_gray, w.r_dot, margin)) rects.push_back(r);
  std::vector<LevelSample> samples;
  for (const cv::Rect& r : rects)
    samples.push_back({{r.x + (r.width - 1) / 2.0, r.y + (r.height - 1) / 2.0}, cv::mean(im.ref_gray(r))[0]});
  const FalloffField field = FitFalloffField(samples, im.reference.size(), terms);
  out.falloff_fitted = field.fitted;
  if (!field.fitted) return;
  const double centre = field.At(field.centre);
  cv::Mat f(im.reference.size(), CV_32F);
  for (int y = 0; y < f.rows; ++y)
    for (int x = 0; x < f.cols; ++x)
      f.at<float>(y, x) = static_cast<float>(std::max(0.05, field.At({double(x), double(y)}) / centre));
  out.falloff_corner = std::min(std::min(f.at<float>(0, 0), f.at<float>(0, f.cols - 1)),
                                std::min(f.at<float>(f.rows - 1, 0), f.at<float>(f.rows - 1, f.cols - 1)));
  const bool shared = im.ref_gain_ch[0].data == im.ref_ch[0].data;
  for (cv::Mat* m : {&im.ref_gray, &im.cap_gray}) *m = *m / f;
  for (auto* v : {&im.ref_ch, &im.cap_ch})
    for (cv::Mat& m : *v) m = m / f;
  if (shared) {
    im.ref_gain_ch = im.ref_ch, im.cap_gain_ch = im.cap_ch;
  } else {
    for (auto* v : {&im.ref_gain_ch, &im.cap_gain_ch})
      for (cv::Mat& m : *v) m = m / f;
  }
}

}  // namespace lgtsim::calibration::detail
