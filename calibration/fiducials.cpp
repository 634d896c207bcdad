#include "calibration/fiducials.h"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <numbers>

#include "core/error.h"

namespace lgtsim::calibration {

namespace {

// Ring just outside the centroid window from which the background is taken.
constexpr double kRingInnerGapPx = 1.0, kRingWidthPx = 4.0;

// Ring pixels further than this from the background plane (relative to its
// level) are not paper; more than kMaxRingOutliers of them: occluded.
constexpr double kRingOutlierContrast = 0.12, kMaxRingOutliers = 0.03;

double Percentile(std::vector<float> v, double q) {
  if (v.empty()) return 0;
  const size_t k = std::min(v.size() - 1, static_cast<size_t>(q * (v.size() - 1)));
  std::nth_element(v.begin(), v.begin() + k, v.end());
  return v[k];
}

// The background under a dot: a plane a + b (x - cx) + c (y - cy) fitted to
// the ring by least squares, refitted without the pixels more than
// kRingOutlierContrast of its level off it (print or an occluder's edge), so
// that vignetting's ramp across the window is removed, not just its mean.
struct BackgroundPlane {
  double level = 0, gx = 0, gy = 0, cx = 0, cy = 0;
  double outlier_fraction = 0;
  double At(double x, double y) const { return level + gx * (x - cx) + gy * (y - cy); }
};

BackgroundPlane FitRingBackground(const cv::Mat& img, double cx, double cy, double ring_in, double ring_out) {
  struct Px {
    double dx, dy, v;
  };
  std::vector<Px> ring;
  std::vector<float> values;
  for (int y = static_cast<int>(std::floor(cy - ring_out)); y <= static_cast<int>(std::ceil(cy + ring_out));
       ++y)
    for (int x = static_cast<int>(std::floor(cx - ring_out)); x <= static_cast<int>(std::ceil(cx + ring_out));
         ++x) {
      const double d = std::hypot(x - cx, y - cy);
      if (d >= ring_in && d <= ring_out) {
        ring.push_back({x - cx, y - cy, img.at<float>(y, x)});
        values.push_back(img.at<float>(y, x));
      }
    }
  BackgroundPlane p;
  p.cx = cx, p.cy = cy;
  p.level = Percentile(values, 0.5);  // the start: the ring's median, flat
  for (int pass = 0; pass < 2; ++pass) {
    cv::Matx33d a = cv::Matx33d::zeros();
    cv::Vec3d b(0, 0, 0);
    int outliers = 0;
    for (const Px& q : ring) {
      if (std::abs(q.v - p.At(cx + q.dx, cy + q.dy)) > kRingOutlierContrast * std::abs(p.level)) {
        ++outliers;
        continue;
      }
      const cv::Vec3d f(1, q.dx, q.dy);
      a += f * f.t();
      b += q.v * f;
    }
    p.outlier_fraction = ring.empty() ? 1.0 : outliers / static_cast<double>(ring.size());
    cv::Vec3d sol;
    if (!cv::solve(a, b, sol, cv::DECOMP_SVD)) break;
    p.level = sol[0], p.gx = sol[1], p.gy = sol[2];
  }
  // The background the darkness is taken against: the median of the ring's
  // paper (its outliers left out). The plane served to tell paper from what
  // is not; its slope is not subtracted: the calibration flattens the
  // camera's falloff first (lens_calibration.h, step 0b), and a fitted slope
  // follows JPEG's blocks and the blurred dots' tails more than any ramp
  // left (measured: red's index error through JPEG 90 at 2.25 D, -0.00045
  // flat against -0.00112 with the slope).
  std::vector<float> flat;
  for (const Px& q : ring)
    if (std::abs(q.v - p.At(cx + q.dx, cy + q.dy)) <= kRingOutlierContrast * std::abs(p.level))
      flat.push_back(static_cast<float>(q.v));
  if (!flat.empty()) p.level = Percentile(flat, 0.5);
  p.gx = p.gy = 0;
  return p;
}

}  // namespace

std::vector<Fiducial> DetectFiducials(const cv::Mat& gray, const FiducialDetectionOptions& o) {
  Require(!gray.empty() && gray.type() == CV_32FC1, "fiducial detection needs a single-channel float image");
  // 1. Local white level: a max filter wider than any dot, smoothed.
  const int k = 2 * static_cast<int>(std::ceil(1.5 * o.max_radius_px)) + 1;
  cv::Mat white;
  cv::dilate(gray, white, cv::getStructuringElement(cv::MORPH_RECT, {k, k}));
  cv::blur(white, white, {k, k});
  // 2. Contrast mask, ignoring regions far darker than the chart's paper
  //    (a dark frame around the chart has only noise to threshold).
  std::vector<float> sample;
  for (int y = 0; y < white.rows; y += 7)
    for (int x = 0; x < white.cols; x += 7) sample.push_back(white.at<float>(y, x));
  const double paper = Percentile(sample, 0.99);
  Require(paper > 0, "the image is black: no chart to find fiducials on");
  cv::Mat mask(gray.size(), CV_8UC1, cv::Scalar(0));
  for (int y = 0; y < gray.rows; ++y)
    for (int x = 0; x < gray.cols; ++x) {
      const float w = white.at<float>(y, x);
      if (w > 0.25 * paper && (w - gray.at<float>(y, x)) > o.contrast_threshold * w)
        mask.at<uint8_t>(y, x) = 255;
    }
  // 3. Connected components that look like discs.
  cv::Mat labels, stats, centroids;
  const int n = cv::connectedComponentsWithStats(mask, labels, stats, centroids, 8, CV_32S);
  std::vector<Fiducial> found;
  for (int i = 1; i < n; ++i) {
    const int bx = stats.at<int>(i, cv::CC_STAT_LEFT), by = stats.at<int>(i, cv::CC_STAT_TOP);
    const int bw = stats.at<int>(i, cv::CC_STAT_WIDTH), bh = stats.at<int>(i, cv::CC_STAT_HEIGHT);
    const int area = stats.at<int>(i, cv::CC_STAT_AREA);
    if (bx == 0 || by == 0 || bx + bw == gray.cols || by + bh == gray.rows) continue;  // cut by the border
    const double r = std::sqrt(area / std::numbers::pi);
    if (r < o.min_radius_px || r > o.max_radius_px) continue;
    const double fill = area / static_cast<double>(bw * bh);  // a disc fills pi/4 = 0.785 of its box
    const double aspect = std::max(bw, bh) / static_cast<double>(std::min(bw, bh));
    if (fill < 0.6 || fill > 0.95 || aspect > 1.35) continue;
    // Second moments: a disc of radius r has sxx = syy = r^2 / 4, sxy = 0.
    const double cx = centroids.at<double>(i, 0), cy = centroids.at<double>(i, 1);
    double sxx = 0, syy = 0, sxy = 0;
    for (int y = by; y < by + bh; ++y)
      for (int x = bx; x < bx + bw; ++x)
        if (labels.at<int>(y, x) == i) {
          sxx += (x - cx) * (x - cx);
          syy += (y - cy) * (y - cy);
          sxy += (x - cx) * (y - cy);
        }
    sxx /= area, syy /= area, sxy /= area;
    const double tr = sxx + syy, det = sxx * syy - sxy * sxy;
    const double disc = std::sqrt(std::max(0.0, tr * tr / 4 - det));
    const double l1 = tr / 2 + disc, l2 = tr / 2 - disc;
    if (tr < 0.75 * r * r / 2 || tr > 1.3 * r * r / 2 || l2 <= 0 || l1 / l2 > 1.6) continue;
    found.push_back({cx, cy, r});
  }
  // 4. Fiducials share one size; drop blobs far from the median radius.
  if (found.size() >= 3) {
    std::vector<float> radii;
    for (const Fiducial& f : found) radii.push_back(static_cast<float>(f.radius_px));
    const double med = Percentile(radii, 0.5);
    std::erase_if(found,
                  [&](const Fiducial& f) { return f.radius_px < 0.7 * med || f.radius_px > 1.4 * med; });
  }
  return found;
}

Centroid RefineCentroid(const cv::Mat& img, double x0, double y0, double R, double search) {
  Require(!img.empty() && img.type() == CV_32FC1, "centroids need a single-channel float image");
  Centroid out;
  double cx = x0, cy = y0;
  // 1. Coarse: the nearest dark blob within `search` of the prediction.
  if (search > 0) {
    const int rr = static_cast<int>(std::ceil(search + R));
    const cv::Rect roi = cv::Rect(static_cast<int>(std::floor(x0)) - rr,
                                  static_cast<int>(std::floor(y0)) - rr, 2 * rr + 2, 2 * rr + 2) &
                         cv::Rect(0, 0, img.cols, img.rows);
    if (roi.width < 3 || roi.height < 3) return out;
    const cv::Mat w = img(roi);
    std::vector<float> values(w.begin<float>(), w.end<float>());
    const double white = Percentile(values, 0.9);  // paper dominates the window
    if (white <= 0) return out;
    cv::Mat mask = (w < 0.88 * white);  // 12 % contrast: a dot blurred to 3x its radius still shows
    cv::Mat labels, stats, centroids;
    const int n = cv::connectedComponentsWithStats(mask, labels, stats, centroids, 8, CV_32S);
    double best = search;
    bool any = false;
    for (int i = 1; i < n; ++i) {
      if (stats.at<int>(i, cv::CC_STAT_AREA) < 4) continue;
      const double bx = centroids.at<double>(i, 0) + roi.x, by = centroids.at<double>(i, 1) + roi.y;
      const double d = std::hypot(bx - x0, by - y0);
      if (d <= best) best = d, cx = bx, cy = by, any = true;
    }
    if (!any) return out;
  }
  // 2. Fine: darkness-weighted centroid in a window re-centred to convergence,
  //    against the ring's background plane.
  const double ring_in = R + kRingInnerGapPx, ring_out = R + kRingInnerGapPx + kRingWidthPx;
  const double sx0 = cx, sy0 = cy;
  BackgroundPlane bg;
  double mass = 0, mx = 0, my = 0;
  for (int it = 0; it < 30; ++it) {
    const int x_lo = static_cast<int>(std::floor(cx - ring_out)),
              x_hi = static_cast<int>(std::ceil(cx + ring_out));
    const int y_lo = static_cast<int>(std::floor(cy - ring_out)),
              y_hi = static_cast<int>(std::ceil(cy + ring_out));
    if (x_lo < 0 || y_lo < 0 || x_hi >= img.cols || y_hi >= img.rows) return out;
    bg = FitRingBackground(img, cx, cy, ring_in, ring_out);
    mass = mx = my = 0;
    for (int y = y_lo; y <= y_hi; ++y)
      for (int x = x_lo; x <= x_hi; ++x)
        if (std::hypot(x - cx, y - cy) <= R) {
          const double w = bg.At(x, y) - img.at<float>(y, x);
          mass += w, mx += w * x, my += w * y;
        }
    if (!(mass > 0)) return out;
    const double nx = mx / mass, ny = my / mass;
    const double move = std::hypot(nx - cx, ny - cy);
    cx = nx, cy = ny;
    if (std::hypot(cx - sx0, cy - sy0) > R) return out;  // ran off the dot
    if (move < 1e-4) break;
  }
  out.background = bg.level;
  out.ring_outliers = bg.outlier_fraction;
  if (bg.outlier_fraction >
      kMaxRingOutliers) {  // an occluder (or ink) crosses the ring: its centroid would move
    out.occluded = true;
    return out;
  }
  double var = 0;
  for (int y = static_cast<int>(std::floor(cy - R)); y <= static_cast<int>(std::ceil(cy + R)); ++y)
    for (int x = static_cast<int>(std::floor(cx - R)); x <= static_cast<int>(std::ceil(cx + R)); ++x) {
      const double d2 = (x - cx) * (x - cx) + (y - cy) * (y - cy);
      if (d2 <= R * R) var += (bg.At(x, y) - img.at<float>(y, x)) * d2;
    }
  out.ok = true;
  out.x = cx, out.y = cy, out.mass = mass, out.variance_px2 = var / mass;
  return out;
}

double MedianNearestSpacing(const std::vector<cv::Point2d>& p) {
  if (p.size() < 2) return 0;
  std::vector<float> d;
  for (size_t i = 0; i < p.size(); ++i) {
    double best = 1e300;
    for (size_t j = 0; j < p.size(); ++j)
      if (i != j) best = std::min(best, cv::norm(p[i] - p[j]));
    d.push_back(static_cast<float>(best));
  }
  return Percentile(d, 0.5);
}

cv::Matx23d FitAffine(const std::vector<cv::Point2d>& src, const std::vector<cv::Point2d>& dst) {
  Require(src.size() == dst.size() && src.size() >= 3, "an affine fit needs at least 3 point pairs");
  cv::Mat a(static_cast<int>(src.size()), 3, CV_64F), bx(a.rows, 1, CV_64F), by(a.rows, 1, CV_64F);
  for (int i = 0; i < a.rows; ++i) {
    a.at<double>(i, 0) = src[i].x, a.at<double>(i, 1) = src[i].y, a.at<double>(i, 2) = 1;
    bx.at<double>(i) = dst[i].x, by.at<double>(i) = dst[i].y;
  }
  cv::Mat px, py;
  cv::solve(a, bx, px, cv::DECOMP_SVD);
  cv::solve(a, by, py, cv::DECOMP_SVD);
  return {px.at<double>(0), px.at<double>(1), px.at<double>(2),
          py.at<double>(0), py.at<double>(1), py.at<double>(2)};
}

}  // namespace lgtsim::calibration
