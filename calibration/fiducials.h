// Dot fiducials of an eye chart: detection, sub-pixel centroids, affine fits.
//
// A fiducial is a dark round dot on white paper. DetectFiducials finds them
// in one image: the local white level is a max filter larger than a dot, the
// contrast (white - I) / white is thresholded, and connected components that
// are round (fill ratio, aspect, second moments of a disc) and of a common
// size are kept. RefineCentroid then gives the sub-pixel centre of one dot in
// one channel: the darkness (background - I) is summed with its pixel
// coordinates in a circular window re-centred until it stops moving, the
// background being the median of a ring just outside the window. A plane
// fitted to the ring tells its paper from what is not: ring pixels more than
// 12 % off it are left out of the median, and when they are more than 3 % of
// the ring, something that is not paper crosses it (an occluder's edge) and
// the dot is refused (occluded), not centroided. (Vignetting's ramp is taken
// off the whole image before, lens_calibration.h step 0b.) Blur by any
// point-symmetric PSF (defocus, astigmatism, diffraction) moves the darkness
// but not its centroid, and an affine map of the image maps the centroid
// affinely, which is what the lens calibration relies on. The darkness is not
// clipped at zero, so pixel noise leaves the centroid unbiased.
//
// Coordinates are pixels, x right, y down, pixel centres at integers.
// Errors throw lgtsim::Error.
#pragma once
#include <opencv2/core.hpp>

#include <vector>

namespace lgtsim::calibration {

struct Fiducial {
  double x = 0, y = 0;   // centre, px
  double radius_px = 0;  // equivalent radius of the thresholded dot
};

struct FiducialDetectionOptions {
  double min_radius_px = 2.5;       // smaller blobs are noise or print texture
  double max_radius_px = 40.0;      // larger ones are letters or patches
  double contrast_threshold = 0.4;  // (white - I) / white inside a dot
};

// Dark round dots in a single-channel CV_32F image (linear light).
std::vector<Fiducial> DetectFiducials(const cv::Mat& gray, const FiducialDetectionOptions& options = {});

struct Centroid {
  bool ok = false;
  double x = 0, y = 0;       // px
  double mass = 0;           // summed darkness (linear units x px^2)
  double variance_px2 = 0;   // trace of the darkness' second moments about the centre
  double background = 0;     // the background plane's level at the centre
  double ring_outliers = 0;  // fraction of the ring off the background plane
  bool occluded = false;     // the ring is not paper (an occluder's edge): not centroided
};

// Sub-pixel centre of the dot near (x0, y0) in a single-channel CV_32F
// image, with a circular window of `window_radius_px`. With `search_radius_px`
// > 0 the dot may lie that far from (x0, y0): the nearest dark blob in reach
// is taken first. Fails (ok = false) when the window leaves the image, no dark
// blob is in reach, the darkness does not sum to a positive mass, or the
// ring is occluded (Centroid::occluded).
Centroid RefineCentroid(const cv::Mat& channel, double x0, double y0, double window_radius_px,
                        double search_radius_px = 0);

// Median distance from each point to its nearest neighbour (0 for < 2 points).
double MedianNearestSpacing(const std::vector<cv::Point2d>& points);

// Least-squares affine map (2x3, dst ~ A src) from point pairs; needs >= 3
// non-collinear pairs.
cv::Matx23d FitAffine(const std::vector<cv::Point2d>& src, const std::vector<cv::Point2d>& dst);

inline cv::Point2d Apply(const cv::Matx23d& a, const cv::Point2d& p) {
  return {a(0, 0) * p.x + a(0, 1) * p.y + a(0, 2), a(1, 0) * p.x + a(1, 1) * p.y + a(1, 2)};
}

}  // namespace lgtsim::calibration
