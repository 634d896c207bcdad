// The image of a single point (the tree's point spread function): a black
// scene of one depth plane at `diopters` with one white pixel at its centre,
// gathered through the eye's tree. The result is energy-normalised (it sums to
// 1): pixel c receives weight * I(c + offset), so the footprint is the ray
// pattern mirrored through the centre, as a lens images it. Used by
// `lgtsim psf` and by the tests that check blur size and orientation against
// optics-model.md's defocus formula f_px * A * |D - (S + a)|.
#pragma once
#include <opencv2/core.hpp>

#include "core/eye.h"
#include "core/pupil.h"
#include "lgt/footprint_gather.h"

namespace lgtsim {

// Side of the square image that holds the whole blur with a margin.
int PointSpreadSize(const Eye& eye, double diopters, double focal_px);

// CV_32FC1 image of side `size` (odd; 0 = PointSpreadSize), point at the centre.
cv::Mat RenderPointSpread(const Eye& eye, const PupilGrid& grid, double diopters, double focal_px,
                          int size = 0);
// The same through the footprint gather with a pupil lattice of radius
// `lattice_radius` (0: ChooseLattice for this blur).
cv::Mat RenderFootprintPointSpread(const Eye& eye, int lattice_radius, double diopters, double focal_px,
                                   int size = 0);

// The uniform ellipse with a PSF's second moments: a uniform disc of diameter
// d has variance d^2 / 16 along every axis, so each diameter is 4 sqrt of a
// principal variance. Channels are summed; the angle of the major axis is in
// display coordinates (x right, y up), counter-clockwise in [0, 180). Unlike
// the sphero-cylinder's f_px * A * |dD|, it holds whatever the PSF carries:
// higher orders, diffraction, chromatic spread.
struct MomentEllipse {
  double major_px = 0, minor_px = 0, major_angle_deg = 0;
  double sum = 0;  // total weight
};
MomentEllipse MeasureMomentEllipse(const cv::Mat& psf);

}  // namespace lgtsim
