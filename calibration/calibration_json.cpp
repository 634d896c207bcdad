// The JSON that `lgtsim calibrate` writes (lens_calibration.h's ToJson).
#include <cmath>

#include "calibration/lens_calibration.h"

namespace lgtsim::calibration {

nlohmann::json ToJson(const LensCalibration& c) {
  using nlohmann::json;
  auto num = [](double v) { return std::isfinite(v) ? json(v) : json(nullptr); };
  auto values = [&](const auto& es, double scale = 1.0) {
    json a = json::array();
    for (const Estimate& e : es) a.push_back(num(e.value * scale));
    return a;
  };
  auto stds = [&](const auto& es, double scale = 1.0) {
    json a = json::array();
    for (const Estimate& e : es) a.push_back(num(e.std * scale));
    return a;
  };
  auto budget = [&](const Estimate& e, double scale = 1.0) {
    const ErrorBudget& b = e.budget;
    return json{{"statistical", num(b.statistical * scale)},
                {"camera_scale", num(b.camera_scale * scale)},
                {"distortion", num(b.distortion * scale)},
                {"vignetting", num(b.vignetting * scale)},
                {"quantisation", num(b.quantisation * scale)},
                {"jpeg", num(b.jpeg * scale)},
                {"tone_curve", num(b.tone_curve * scale)},
                {"exposure", num(b.exposure * scale)},
                {"tilt", num(b.tilt * scale)}};
  };
  json j;
  j["lens"] = {
      {"sphere_D", c.lens.sphere_D}, {"cylinder_D", c.lens.cylinder_D}, {"axis_deg", c.lens.axis_deg}};
  j["center_px"] = {c.center_px.x, c.center_px.y};
  j["chart_distance_m"] = num(c.chart_distance_m);  // null: infinity (eq. 5)
  j["vertex_distance_mm"] = num(c.vertex_distance_m.value * 1000);
  j["vertex_distance_std_mm"] = num(c.vertex_distance_m.std * 1000);
  j["vertex_distance_observable"] = c.vertex_distance_m.observable;
  // A sphere: v for a camera scale within its stated tolerance (null: the scale was fitted).
  j["vertex_distance_interval_mm"] = {num(c.vertex_interval_m[0] * 1000), num(c.vertex_interval_m[1] * 1000)};
  j["refractive_index_scale_halfwidth"] = {c.index_scale_halfwidth[0], c.index_scale_halfwidth[1],
                                           c.index_scale_halfwidth[2]};
  j["nominal_lens"] = {{"sphere_D", c.nominal_lens.sphere_D},
                       {"cylinder_D", c.nominal_lens.cylinder_D},
                       {"axis_deg", c.nominal_lens.axis_deg}};
  j["tilt_measured"] = c.tilt_tan2.observable;  // a sphere without a given tilt: from its meridians
  j["tilt_deg"] = num(c.tilt_deg);
  j["tilt_axis_deg"] = num(c.tilt_axis_deg);
  j["tilt_tan2"] = num(c.tilt_tan2.value);
  j["tilt_tan2_std"] = num(c.tilt_tan2.std);
  j["tilt_suspected"] = c.tilt_suspected;
  // A cylinder without --tilt: how far a tilt within the stated tolerance moves v and the indices.
  j["vertex_distance_tilt_halfwidth_mm"] = c.tilt_halfwidth[0] * 1000;
  j["refractive_index_tilt_halfwidth"] = {c.tilt_halfwidth[1], 0.0, c.tilt_halfwidth[2]};
  j["axis_offset_suspected"] = c.axis_offset_suspected;
  j["exposure_ratio"] = c.exposure_ratio;  // the gains are divided by it
  j["exposure_source"] = c.exposure_source;
  j["meridian_observable"] = {c.meridian_observable[0], c.meridian_observable[1]};
  j["magnification"] = values(c.magnification[1]);
  j["magnification_std"] = stds(c.magnification[1]);
  j["magnification_per_channel"] = {values(c.magnification[0]), values(c.magnification[1]),
                                    values(c.magnification[2])};
  j["magnification_per_channel_std"] = {stds(c.magnification[0]), stds(c.magnification[1]),
                                        stds(c.magnification[2])};
  j["axis_offset_deg"] = num(c.axis_offset_deg.value);
  j["axis_offset_std_deg"] = num(c.axis_offset_deg.std);
  j["rotation_deg"] = num(c.rotation_deg.value);
  j["camera_scale"] = num(c.camera_scale.value);
  j["camera_scale_std"] = num(c.camera_scale.std);
  j["camera_scale_fitted"] = c.camera_scale.observable;  // false: taken as 1 within its stated tolerance
  j["translation_px"] = values(c.translation_px);
  j["distortion_fitted"] = c.distortion.observable;  // no camera model: kappa fitted about the image centre
  j["distortion_kappa"] = num(c.distortion.value);
  j["distortion_kappa_std"] = num(c.distortion.std);
  j["distortion_kappa2"] = num(c.distortion_kappa2.value);
  j["distortion_kappa2_std"] = num(c.distortion_kappa2.std);
  j["distortion_k2"] = num(c.distortion_k2);
  j["distortion_k1"] = num(c.distortion_k1);  // OpenCV's k1 it amounts to (null: focal length unknown)
  // Each standard error's parts (ErrorBudget; docs/model-choices.md): the std is their root sum of squares.
  json mb = json::array();
  for (const auto& ch : c.magnification) mb.push_back({budget(ch[0]), budget(ch[1])});
  json gb = json::array(), ib = json::array();
  for (const Estimate& e : c.gain) gb.push_back(budget(e));
  for (const Estimate& e : c.refractive_index) ib.push_back(budget(e));
  j["standard_error_budget"] = {{"vertex_distance_mm", budget(c.vertex_distance_m, 1000)},
                                {"magnification_per_channel", mb},
                                {"refractive_index", ib},
                                {"gain", gb}};
  j["gain"] = values(c.gain);
  j["gain_std"] = stds(c.gain);
  j["gain_observable"] = c.gain[0].observable;
  j["refractive_index"] = values(c.refractive_index);
  j["refractive_index_std"] = stds(c.refractive_index);
  j["refractive_index_observable"] = c.refractive_index[0].observable;
  j["dispersion_resolved"] = c.dispersion_resolved;
  j["refractive_index_reference"] = "green fixed at mu_y = 1.5085 (the paper's reference wavelength)";
  json power = json::array();
  for (const auto& p : c.channel_power_D) power.push_back({num(p[0]), num(p[1])});
  j["channel_power_D"] = power;  // [channel][axis, perp], the lens' power per channel
  j["fiducials_reference"] = c.fiducials_reference;
  j["fiducials_matched"] = c.fiducials_matched;
  j["white_cells"] = c.white_cells;
  j["white_cells_rejected"] = c.white_cells_rejected;
  j["white_balance_change_suspected"] = c.white_balance_change_suspected;
  j["falloff_fitted"] = c.falloff_fitted;
  // from the chart's step wedge: log u = g1 log d + g2 (log d)^2
  j["tone_curve_fitted"] = c.tone_curve_fitted;
  j["tone_curve"] = {c.tone_curve[0], c.tone_curve[1]};
  j["tone_curve_rms"] = c.tone_curve_rms;
  j["falloff_corner"] = c.falloff_corner;  // the field at the darker corner over the centre
  j["fiducials_occluded"] = c.fiducials_occluded;
  j["fiducials_lost"] = c.fiducials_lost;
  j["rms_residual_px"] = c.rms_residual_px;
  j["blur_px"] = c.blur_px;
  j["blur_expected_px"] = num(c.blur_expected_px);  // null: not checked (focal length unknown)
  j["blur_std_px"] = c.blur_std_px;
  j["blur_agrees"] = c.blur_agrees;
  j["jpeg_colour_undone_fraction"] = {c.jpeg_colour_undone[0], c.jpeg_colour_undone[1]};
  j["jpeg_dc_steps"] = {{c.jpeg_dc_steps[0][0], c.jpeg_dc_steps[0][1]},
                        {c.jpeg_dc_steps[1][0], c.jpeg_dc_steps[1][1]}};
  j["undistorted"] = c.undistorted;  // both photographs undistorted with the camera model (--camera)
  j["converged"] = c.converged;
  j["warnings"] = c.warnings;
  j["corrections"] = CorrectionsToJson(c.corrections);
  return j;
}

}  // namespace lgtsim::calibration
