#include "core/worn_lens.h"

#include <opencv2/imgproc.hpp>

#include <cmath>
#include <cstdio>

#include "core/error.h"

namespace lgtsim {

namespace {
std::string Shortest(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.4g", v);
  return buf;
}
}  // namespace

TrialLens WornLensFromPrescription(const std::string& rx, double vertex_m) {
  const SphereCylinderAxis p = ParseSphereCylinderAxis(rx, "worn lens", "SPH CYL x AXIS");
  TrialLens lens;
  lens.sphere_D = p.sphere_D;
  lens.cylinder_D = p.cylinder_D;
  lens.axis_deg = DisplayAxisFromClinical(p.axis_deg);
  lens.vertex_m = vertex_m;
  lens.transmission = 1.0;
  ValidateTrialLens(lens);
  // Worn lenses magnify by 1/(1 - vF) per meridian: some 0.8..1.3 for the
  // strongest spectacles (+-20 D at 12 mm). Beyond 0.5..2 the lens's focus
  // nears the eye and nothing worn is meant (+83 D at 12 mm: 250x).
  for (const double F : {lens.PowerAlongAxis(), lens.PowerAcrossAxis()}) {
    const double magnification = 1 / (1 - vertex_m * F);
    Require(magnification >= 0.5 && magnification <= 2,
            "worn lens '" + rx + "' at " + Shortest(vertex_m * 1e3) +
                " mm: spectacle magnification 1/(1 - vF) = " + Shortest(magnification) +
                " along a meridian of " + Shortest(F) +
                " D, beyond any worn lens (0.5..2): a lower power or a smaller vertex distance");
  }
  return lens;
}

PowerMatrix EffectivePowerMatrix(const TrialLens& lens) {
  ValidateTrialLens(lens);
  const double along = EffectivePower(lens.PowerAlongAxis(), lens.vertex_m);
  const double across = EffectivePower(lens.PowerAcrossAxis(), lens.vertex_m);
  return ToPowerMatrix(Refraction{along, across - along, lens.axis_deg});
}

Refraction ResidualRefraction(const Refraction& eye, const TrialLens& lens) {
  return FromPowerMatrix(ToPowerMatrix(eye) + EffectivePowerMatrix(lens));
}

TrialLens FullCorrection(const Refraction& eye, double v) {
  Require(std::isfinite(v) && v >= 0 && v < 1, "vertex distance must be in [0, 1) m");
  auto lens_for = [v](double e) {
    Require(1 - v * e != 0, "no spectacle lens at this vertex distance corrects this eye");
    return -e / (1 - v * e);
  };
  TrialLens lens;
  lens.sphere_D = lens_for(eye.sphere_D);
  lens.cylinder_D = lens_for(eye.sphere_D + eye.cylinder_D) - lens.sphere_D;
  lens.axis_deg = eye.axis_deg;
  lens.vertex_m = v;
  lens.transmission = 1.0;
  ValidateTrialLens(lens);
  return lens;
}

std::string PrescriptionText(const TrialLens& lens) {
  char buf[120];
  // + 0.0 turns a negative zero into "+0.00"; the axis map is its own inverse.
  std::snprintf(buf, sizeof buf, "%+.2f %+.2f x %.0f", lens.sphere_D + 0.0, lens.cylinder_D + 0.0,
                DisplayAxisFromClinical(lens.axis_deg));
  return buf;
}

double DioptersThroughLens(double D, double F, double v) {
  Require(std::isfinite(D) && D > 0 && v * D < 1, "a point must lie beyond the worn lens");
  const double at_lens = D / (1 - v * D);  // 1 / (z - v)
  const double after = at_lens - F;
  Require(1 + v * after != 0, "a point is imaged at the eye by the worn lens");
  return after / (1 + v * after);
}

double RenderDiopters(double D, const TrialLens& lens) {
  const double F = lens.sphere_D + lens.cylinder_D / 2;  // spherical equivalent
  if (lens.vertex_m == 0) return D;
  return DioptersThroughLens(D, F, lens.vertex_m) + EffectivePower(F, lens.vertex_m);
}

cv::Matx23d WornLensMagnificationMap(const TrialLens& lens, cv::Size size) {
  ValidateTrialLens(lens);
  return MagnificationMap(SpectacleMagnification(lens.PowerAlongAxis(), lens.vertex_m),
                          SpectacleMagnification(lens.PowerAcrossAxis(), lens.vertex_m), lens.axis_deg, size);
}

RgbdScene SceneThroughLens(const RgbdScene& s, const TrialLens& lens) {
  ValidateTrialLens(lens);
  RgbdScene out = s;
  // New images: out's headers share s's pixels, and warpAffine into a
  // destination of the source's size writes into that buffer, which the
  // depth loop below then changes too (the input scene was overwritten).
  out.color = cv::Mat();
  out.depth_m = cv::Mat();
  const cv::Matx23d map = WornLensMagnificationMap(lens, s.color.size());
  cv::warpAffine(s.color, out.color, cv::Mat(map), s.color.size(), cv::INTER_LINEAR, cv::BORDER_REPLICATE);
  cv::warpAffine(s.depth_m, out.depth_m, cv::Mat(map), s.depth_m.size(), cv::INTER_NEAREST,
                 cv::BORDER_REPLICATE);
  if (lens.vertex_m > 0)
    for (int r = 0; r < out.depth_m.rows; ++r) {
      float* z = out.depth_m.ptr<float>(r);
      for (int c = 0; c < out.depth_m.cols; ++c) {
        Require(z[c] > lens.vertex_m, "the scene has a point at or before the worn lens's vertex distance");
        z[c] = static_cast<float>(1.0 / RenderDiopters(1.0 / z[c], lens));
      }
    }
  return out;
}

}  // namespace lgtsim
