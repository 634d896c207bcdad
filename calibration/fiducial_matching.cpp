// Step 1 of the calibration (lens_calibration.h): the fiducials found in the
// reference (or taken from the layout), matched in the capture from the
// nominal lens's map, the capture's blur measured, and every dot centroided
// per channel in both photographs.
#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "calibration/fit_steps.h"
#include "calibration/measurements.h"
#include "core/error.h"
#include "core/statistics.h"

namespace lgtsim::calibration::detail {

namespace {

// ECC (Evangelidis & Psarakis) affine alignment of reduced, smoothed images,
// started from `init`; returns `init` when ECC fails.
cv::Matx23d EccAlign(const cv::Mat& ref_gray, const cv::Mat& cap_gray, const cv::Matx23d& init) {
  const double s = std::min(1.0, 480.0 / std::max(ref_gray.cols, ref_gray.rows));
  cv::Mat r, c;
  cv::resize(ref_gray, r, {}, s, s, cv::INTER_AREA);
  cv::resize(cap_gray, c, {}, s, s, cv::INTER_AREA);
  // Reduced pixel coordinates: x_s = s x + o, o = (s - 1) / 2.
  const double o = (s - 1) / 2;
  const cv::Matx33d to_small(s, 0, o, 0, s, o, 0, 0, 1), to_full = to_small.inv();
  const cv::Matx33d init3(init(0, 0), init(0, 1), init(0, 2), init(1, 0), init(1, 1), init(1, 2), 0, 0, 1);
  const cv::Matx33d w_small = to_small * init3 * to_full;
  cv::Mat warp = (cv::Mat_<float>(2, 3) << w_small(0, 0), w_small(0, 1), w_small(0, 2), w_small(1, 0),
                  w_small(1, 1), w_small(1, 2));
  try {
    cv::findTransformECC(r, c, warp, cv::MOTION_AFFINE,
                         cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 200, 1e-6),
                         cv::noArray(), 5);
  } catch (const cv::Exception&) {
    return init;
  }
  const cv::Matx33d w3(warp.at<float>(0, 0), warp.at<float>(0, 1), warp.at<float>(0, 2), warp.at<float>(1, 0),
                       warp.at<float>(1, 1), warp.at<float>(1, 2), 0, 0, 1);
  const cv::Matx33d full = to_full * w3 * to_small;
  return {full(0, 0), full(0, 1), full(0, 2), full(1, 0), full(1, 1), full(1, 2)};
}

// Looks for every reference fiducial near its place under `w` in the capture.
std::vector<Found> FindInCapture(const cv::Mat& cap_gray, const std::vector<cv::Point2d>& ref_pts,
                                 const cv::Matx23d& w, double window, double search, int* expected,
                                 int* occluded = nullptr) {
  std::vector<Found> out;
  int n_expected = 0;
  if (occluded) *occluded = 0;
  for (size_t i = 0; i < ref_pts.size(); ++i) {
    const cv::Point2d p = Apply(w, ref_pts[i]);
    if (!InsideWithMargin(p, cap_gray.size(), window + kRingReachPx + 1)) continue;
    ++n_expected;
    const Centroid c = RefineCentroid(cap_gray, p.x, p.y, window, search);
    if (c.ok) out.push_back({static_cast<int>(i), c});
    if (c.occluded && occluded) ++*occluded;
  }
  if (expected) *expected = n_expected;
  return out;
}

// Singular values of the 2x2 part of an affine map (largest first).
std::array<double, 2> SingularValues(const cv::Matx23d& a) {
  cv::Mat m = (cv::Mat_<double>(2, 2) << a(0, 0), a(0, 1), a(1, 0), a(1, 1)), w;
  cv::SVD::compute(m, w, cv::SVD::NO_UV);
  return {w.at<double>(0), w.at<double>(1)};
}

// The layout's fiducials refined in the reference; those that agree with the
// layout's affine fit (a blob of print may not).
ReferenceDots LayoutDotsInReference(const ChartLayout& l, const cv::Mat& ref_gray) {
  ReferenceDots d;
  Require(!l.fiducials.empty(), "calibration: the chart layout lists no fiducials");
  const double s = ref_gray.cols / static_cast<double>(l.width);
  Require(std::abs(ref_gray.rows - s * l.height) < 0.01 * ref_gray.rows + 1,
          "calibration: the layout's chart (" + std::to_string(l.width) + "x" + std::to_string(l.height) +
              ") does not have the reference's aspect ratio");
  d.layout_to_ref = cv::Matx23d(s, 0, (s - 1) / 2, 0, s, (s - 1) / 2);
  std::vector<cv::Point2d> from, to;
  for (const auto& f : l.fiducials) {
    const cv::Point2d p = Apply(d.layout_to_ref, {f.x, f.y});
    const double r = f.radius_px * s;
    const Centroid ct = RefineCentroid(ref_gray, p.x, p.y, 1.5 * r + 3, 1.5 * r + 3);
    if (!ct.ok) continue;
    from.emplace_back(f.x, f.y);
    to.emplace_back(ct.x, ct.y);
    d.radii.push_back(r);
  }
  Require(to.size() >= 3, "calibration: none of the layout's " + std::to_string(l.fiducials.size()) +
                              " fiducials is in the reference image: is it the chart of this layout?");
  d.layout_to_ref = FitAffine(from, to);
  for (size_t i = 0; i < to.size(); ++i)
    if (cv::norm(Apply(d.layout_to_ref, from[i]) - to[i]) < 2.0) d.pts.push_back(to[i]);
  return d;
}

// 1c. Mass consistency (blurred dots keep their mass), an affine fit,
// outliers beyond five robust sigmas out, the affine map refitted.
void RefineMatches(const cv::Mat& ref_gray, const std::vector<cv::Point2d>& ref_pts, double wide_window,
                   std::vector<Found>& f, cv::Matx23d& affine) {
  std::vector<double> ratio;
  std::vector<Centroid> ref_c(ref_pts.size());
  // Mass relative to the local background: vignetting scales both alike.
  auto relative_mass = [](const Centroid& c) { return c.mass / std::max(1e-6, c.background); };
  for (const Found& m : f) {
    ref_c[m.ref] = RefineCentroid(ref_gray, ref_pts[m.ref].x, ref_pts[m.ref].y, wide_window);
    if (ref_c[m.ref].ok) ratio.push_back(relative_mass(m.cap) / relative_mass(ref_c[m.ref]));
  }
  const double med = Median(ratio);
  std::erase_if(f, [&](const Found& m) {
    if (!ref_c[m.ref].ok) return true;
    const double r = relative_mass(m.cap) / relative_mass(ref_c[m.ref]);
    return !(r > 0.6 * med && r < 1.6 * med);
  });
  if (f.size() < 3) return;
  std::vector<cv::Point2d> s, d;
  for (const Found& m : f) s.push_back(ref_pts[m.ref]), d.emplace_back(m.cap.x, m.cap.y);
  affine = FitAffine(s, d);
  std::vector<double> res;
  for (size_t i = 0; i < f.size(); ++i) res.push_back(cv::norm(Apply(affine, s[i]) - d[i]));
  const double gate = std::max(2.0, Median(res) + 5 * RobustSigma(res));
  std::vector<cv::Point2d> s2, d2;
  for (size_t i = 0; i < f.size(); ++i)
    if (res[i] <= gate) s2.push_back(s[i]), d2.push_back(d[i]);
  if (s2.size() >= 3) affine = FitAffine(s2, d2);
}

}  // namespace

bool InsideWithMargin(const cv::Point2d& p, const cv::Size& s, double margin) {
  return p.x >= margin && p.y >= margin && p.x <= s.width - 1 - margin && p.y <= s.height - 1 - margin;
}

// 1a. The reference's fiducials: the layout's, refined there, or detected.
ReferenceDots FindReferenceDots(const cv::Mat& ref_gray, const CalibrationOptions& opt) {
  ReferenceDots d;
  if (opt.layout) {
    d = LayoutDotsInReference(*opt.layout, ref_gray);
  } else {
    for (const Fiducial& f : DetectFiducials(ref_gray)) {
      d.pts.emplace_back(f.x, f.y);
      d.radii.push_back(f.radius_px);
    }
  }
  Require(!d.pts.empty(), "calibration: no fiducials (dark round dots) found in the reference image");
  Require(static_cast<int>(d.pts.size()) >= opt.min_matched,
          "calibration: only " + std::to_string(d.pts.size()) + " fiducials found in the reference image, " +
              std::to_string(opt.min_matched) + " needed");
  return d;
}

// The focal length in the reference's pixels: the option, else the layout's
// (in its own pixels) times the layout-to-reference scale; 0 when unknown.
double FocalLength(const CalibrationOptions& opt, const ReferenceDots& d) {
  if (opt.focal_px) return *opt.focal_px;
  if (!opt.layout || !(opt.layout->focal_px > 0)) return 0;
  const double scale = std::sqrt(std::abs(d.layout_to_ref(0, 0) * d.layout_to_ref(1, 1) -
                                          d.layout_to_ref(0, 1) * d.layout_to_ref(1, 0)));
  return opt.layout->focal_px * scale;
}

DotWindows WindowsFor(const ReferenceDots& d) {
  DotWindows w;
  w.r_dot = Median(d.radii);
  const double spacing = MedianNearestSpacing(d.pts);
  w.search = 0.3 * spacing;
  w.max_window = std::max(w.r_dot + 2, 0.5 * spacing - kRingReachPx - 2);
  w.wide_window = std::min(w.max_window, std::max(2.5 * w.r_dot, w.r_dot + 12));
  return w;
}

// 1b-1c. Coarse alignment (ECC from the nominal lens, or the nominal lens
// itself, whichever finds more dots), matching, and a second look with the
// matches' affine map.
Matches MatchInCapture(const Images& im, const ReferenceDots& d, const DotWindows& w,
                       const cv::Matx23d& nominal, const CalibrationOptions& opt) {
  Matches m;
  // The identity too: a capture without the lens (refused later, by its v) still matches.
  for (const cv::Matx23d& a :
       {EccAlign(im.ref_gray, im.cap_gray, nominal), nominal, cv::Matx23d(1, 0, 0, 0, 1, 0)}) {
    int e = 0;
    std::vector<Found> f = FindInCapture(im.cap_gray, d.pts, a, w.wide_window, w.search, &e);
    if (f.size() > m.found.size()) m.found = std::move(f), m.expected = e;
  }
  m.affine = nominal;
  Require(static_cast<int>(m.found.size()) >= opt.min_matched,
          "calibration: only " + std::to_string(m.found.size()) + " of the reference's " +
              std::to_string(d.pts.size()) + " fiducials were found in the capture (" +
              std::to_string(opt.min_matched) + " needed): no fiducials there, or not the same chart");
  RefineMatches(im.ref_gray, d.pts, w.wide_window, m.found, m.affine);
  m.found = FindInCapture(im.cap_gray, d.pts, m.affine, w.wide_window, std::min(w.search, 6.0), &m.expected,
                          &m.occluded);
  RefineMatches(im.ref_gray, d.pts, w.wide_window, m.found, m.affine);
  Require(static_cast<int>(m.found.size()) >= opt.min_matched &&
              m.found.size() >= opt.min_matched_fraction * m.expected,
          "calibration: only " + std::to_string(m.found.size()) + " of the " + std::to_string(m.expected) +
              " fiducials expected in the capture were found there: is it a capture of the same chart?");
  return m;
}

// Blur of the capture from the dots' second moments: trace(cap) =
// trace(ref) (M_a^2 + M_p^2) / 2 + trace(PSF); a pillbox of radius b has trace b^2 / 2.
Blur EstimateBlur(const Images& im, const ReferenceDots& d, const DotWindows& w, const Matches& m) {
  Blur b;
  b.sv = SingularValues(m.affine);
  std::vector<double> blur_trace, ref_trace;
  for (const Found& f : m.found) {
    const Centroid r = RefineCentroid(im.ref_gray, d.pts[f.ref].x, d.pts[f.ref].y, w.wide_window);
    if (!r.ok) continue;
    blur_trace.push_back(f.cap.variance_px2 - r.variance_px2 * (b.sv[0] * b.sv[0] + b.sv[1] * b.sv[1]) / 2);
    ref_trace.push_back(r.variance_px2 - w.r_dot * w.r_dot / 2);
  }
  b.capture_px = std::sqrt(2 * std::max(0.0, Median(blur_trace)));
  b.reference_px = std::sqrt(2 * std::max(0.0, Median(ref_trace)));
  // The median's standard error (1.25 sigma / sqrt(n)), carried to the radius: db = dt / b.
  const double trace_se = 1.25 * RobustSigma(blur_trace) / std::sqrt(std::max<size_t>(1, blur_trace.size()));
  b.capture_std_px = trace_se / std::max(0.5, b.capture_px);
  b.ref_window = std::min(w.max_window, w.r_dot + 1.3 * b.reference_px + 3);
  b.cap_window = std::min(w.max_window, b.sv[0] * (w.r_dot + 1.3 * b.reference_px) + 1.3 * b.capture_px + 3);
  return b;
}

// 1d. Per-channel sub-pixel centroids of the matched dots (those centroided in every channel).
std::vector<DotPair> ChannelCentroids(const Images& im, const ReferenceDots& d, const Matches& m,
                                      const Blur& b, int min_matched, LensCalibration& out) {
  std::vector<DotPair> pairs;
  int occluded = m.occluded;
  for (const Found& f : m.found) {
    DotPair p;
    bool ok = true, cut = false;
    for (int ch = 0; ch < 3 && ok; ++ch) {
      const Centroid r = RefineCentroid(im.ref_ch[ch], d.pts[f.ref].x, d.pts[f.ref].y, b.ref_window);
      const Centroid q = RefineCentroid(im.cap_ch[ch], f.cap.x, f.cap.y, b.cap_window);
      ok = r.ok && q.ok;
      cut = r.occluded || q.occluded;
      p.ref[ch] = {r.x, r.y}, p.cap[ch] = {q.x, q.y};
    }
    if (ok) pairs.push_back(p);
    occluded += cut;
  }
  out.fiducials_occluded = occluded;
  out.fiducials_lost = std::max(0, m.expected - static_cast<int>(pairs.size()));
  if (out.fiducials_lost > 0)
    out.warnings.push_back(
        std::to_string(out.fiducials_lost) + " of the " + std::to_string(m.expected) +
        " fiducials expected in the capture were left out, not centroided (" + std::to_string(occluded) +
        " with something other than paper across their background ring: an occluder's edge, "
        "glare; the rest not found where the chart's other dots put them)");
  Require(static_cast<int>(pairs.size()) >= min_matched,
          "calibration: only " + std::to_string(pairs.size()) +
              " fiducials could be centroided in every channel");
  return pairs;
}

}  // namespace lgtsim::calibration::detail
