// The calibration's Ceres residuals, one functor per physical effect, in the
// style of Ceres' examples/simple_bundle_adjuster.cc: a templated operator()
// for automatic differentiation and a static Create(). The model they share
// is described at the top of lens_calibration.h.
#pragma once
#include <ceres/ceres.h>

#include <cmath>

#include "core/spectacle_lens.h"

namespace lgtsim::calibration {

// The camera's radial distortion, undone about its principal point p to
// the fourth power of the radius: x_u = p + (x - p) (1 + kappa1 rho^2 +
// kappa2 rho^4), rho = |x - p| / R, R the frame's half-diagonal (kappa
// dimensionless; OpenCV's k1 = -kappa1 f^2 / R^2 and k2 = 3 k1^2 - kappa2
// f^4 / R^4 to that order, f the focal length in px). Applied to both
// photographs' dots when no camera model is given
// (CalibrationOptions::fit_distortion).
struct RadialUndistortion {
  double px = 0, py = 0, r2 = 1;  // principal point, R^2 (px^2)
  template <typename T>
  void operator()(double x, double y, const T* kappa, T& ux, T& uy) const {
    const double dx = x - px, dy = y - py, rho2 = (dx * dx + dy * dy) / r2;
    const T f = 1.0 + kappa[0] * rho2 + kappa[1] * (rho2 * rho2);
    ux = px + dx * f;
    uy = py + dy * f;
  }
};

// Lens magnification: where a reference fiducial lands in the capture.
// Parameters: pose = (tx, ty px; theta rad, counter-clockwise as displayed),
// axis_offset = (dphi rad), magnification = (M_axis, M_perp) of one channel,
// distortion = (kappa1, kappa2 of RadialUndistortion; held at 0 where a camera model
// undistorted the photographs). Residual: predicted minus observed capture
// position, px, both undistorted.
struct LensMagnificationResidual {
  LensMagnificationResidual(double ref_x, double ref_y, double cap_x, double cap_y, double cx, double cy,
                            double axis_rad, RadialUndistortion undistort = {})
      : ref_x(ref_x),
        ref_y(ref_y),
        cap_x(cap_x),
        cap_y(cap_y),
        cx(cx),
        cy(cy),
        axis_rad(axis_rad),
        undistort(undistort) {}

  template <typename T>
  bool operator()(const T* pose, const T* axis_offset, const T* magnification, const T* distortion,
                  T* residual) const {
    T rx, ry, qx_obs, qy_obs;
    undistort(ref_x, ref_y, distortion, rx, ry);
    undistort(cap_x, cap_y, distortion, qx_obs, qy_obs);
    T p[2];
    Map(pose, axis_offset, magnification, rx, ry, p);
    residual[0] = p[0] - qx_obs;
    residual[1] = p[1] - qy_obs;
    return true;
  }

  // The lens and pose applied to an (undistorted) reference point.
  template <typename T, typename P>
  void Map(const T* pose, const T* axis_offset, const T* magnification, const P& x, const P& y,
           T* out) const {
    using std::cos, std::sin;
    // Chart pose: turn by theta (y down, so counter-clockwise on screen is
    // (x, y) -> (c x + s y, -s x + c y)) and shift.
    const T c = cos(pose[2]), s = sin(pose[2]);
    const P dx = x - cx, dy = y - cy;
    const T qx = c * dx + s * dy + pose[0];
    const T qy = -s * dx + c * dy + pose[1];
    // Lens: M_axis along u = (cos phi, -sin phi), M_perp along w = (sin phi, cos phi).
    const T phi = axis_offset[0] + axis_rad;
    const T ux = cos(phi), uy = -sin(phi);
    const T along = qx * ux + qy * uy;
    const T across = -qx * uy + qy * ux;
    out[0] = cx + magnification[0] * along * ux - magnification[1] * across * uy;
    out[1] = cy + magnification[0] * along * uy + magnification[1] * across * ux;
  }

  static ceres::CostFunction* Create(double ref_x, double ref_y, double cap_x, double cap_y, double cx,
                                     double cy, double axis_rad, RadialUndistortion undistort = {}) {
    return new ceres::AutoDiffCostFunction<LensMagnificationResidual, 2, 3, 1, 2, 2>(
        new LensMagnificationResidual(ref_x, ref_y, cap_x, cap_y, cx, cy, axis_rad, undistort));
  }

  double ref_x, ref_y, cap_x, cap_y, cx, cy, axis_rad;
  RadialUndistortion undistort;
};

// Prior on the camera's distortion where it is fitted: (kappa1, kappa2) /
// sigma (a weak one, so that a lens too weak to show it keeps a covariance).
struct DistortionPriorResidual {
  explicit DistortionPriorResidual(double sigma) : sigma(sigma) {}
  template <typename T>
  bool operator()(const T* kappa, T* residual) const {
    residual[0] = kappa[0] / sigma;
    residual[1] = kappa[1] / sigma;
    return true;
  }
  static ceres::CostFunction* Create(double sigma) {
    return new ceres::AutoDiffCostFunction<DistortionPriorResidual, 2, 2>(new DistortionPriorResidual(sigma));
  }
  double sigma;
};

// Prior on the lens' mounting error: dphi / sigma.
struct AxisPriorResidual {
  explicit AxisPriorResidual(double sigma_rad) : sigma_rad(sigma_rad) {}
  template <typename T>
  bool operator()(const T* axis_offset, T* residual) const {
    residual[0] = axis_offset[0] / sigma_rad;
    return true;
  }
  static ceres::CostFunction* Create(double sigma_rad) {
    return new ceres::AutoDiffCostFunction<AxisPriorResidual, 1, 1>(new AxisPriorResidual(sigma_rad));
  }
  double sigma_rad;
};

// Vertex distance, dispersion and camera scale (appendix A, eq. 5 with the
// chromatic power, for the chart at distance d): one channel's observed
// magnification in one meridian of nominal power P (D, at mu_y) is
// s M_c, M_c = 1 / (1 - v P_c (1 - v / d)), P_c = P (mu_c - 1) / (mu_y - 1)
// (SpectacleMagnification of the ChromaticPower, core/spectacle_lens.h),
// s the camera's own scale change between the two photographs.
// Parameters: vertex = (v, m), index = (mu_c), scale = (s).
// Residual: (s M_c - observed) / sigma.
struct VertexMagnificationResidual {
  VertexMagnificationResidual(double observed, double sigma, double power_D, double mu_y, double distance_m)
      : observed(observed), sigma(sigma), power_D(power_D), mu_y(mu_y), distance_m(distance_m) {}
  template <typename T>
  bool operator()(const T* vertex, const T* index, const T* scale, T* residual) const {
    const T m =
        scale[0] * SpectacleMagnification(ChromaticPower(power_D, index[0], mu_y), vertex[0], distance_m);
    residual[0] = (m - observed) / sigma;
    return true;
  }
  static ceres::CostFunction* Create(double observed, double sigma, double power_D, double mu_y,
                                     double distance_m) {
    return new ceres::AutoDiffCostFunction<VertexMagnificationResidual, 1, 1, 1, 1>(
        new VertexMagnificationResidual(observed, sigma, power_D, mu_y, distance_m));
  }
  double observed, sigma, power_D, mu_y, distance_m;
};

// The stated tolerance on the camera's scale where the data cannot tell it
// from the lens's magnification (a spherical lens): (s - 1) / tolerance.
struct CameraScalePriorResidual {
  explicit CameraScalePriorResidual(double tolerance) : tolerance(tolerance) {}
  template <typename T>
  bool operator()(const T* scale, T* residual) const {
    residual[0] = (scale[0] - 1.0) / tolerance;
    return true;
  }
  static ceres::CostFunction* Create(double tolerance) {
    return new ceres::AutoDiffCostFunction<CameraScalePriorResidual, 1, 1>(
        new CameraScalePriorResidual(tolerance));
  }
  double tolerance;
};

// Lens transmission: one white cell's mean in the capture against the same
// cell's mean in the reference, for one channel. Parameter: gain.
// Residual: capture - gain * reference (linear units).
struct ChannelGainResidual {
  ChannelGainResidual(double reference, double capture) : reference(reference), capture(capture) {}
  template <typename T>
  bool operator()(const T* gain, T* residual) const {
    residual[0] = capture - gain[0] * reference;
    return true;
  }
  static ceres::CostFunction* Create(double reference, double capture) {
    return new ceres::AutoDiffCostFunction<ChannelGainResidual, 1, 1>(
        new ChannelGainResidual(reference, capture));
  }
  double reference, capture;
};

}  // namespace lgtsim::calibration
