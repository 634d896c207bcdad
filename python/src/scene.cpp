// lgtsim.Scene from numpy arrays of any dtype and layout, read with the
// conventions a numpy user expects: uint8 and uint16 colour is sRGB-encoded
// (what imread and PIL give) and decoded exactly as lgtsim decodes the PNG
// it came from; float colour is linear unless color_space="srgb" (what
// torchvision gives). The depth is the depth source's values, read as the
// CLI's scene options say (metric with units, disparity, inverse with scale
// and shift or two anchors, diopters), so a Scene from arrays equals the
// CLI's scene from the same files.
#include <nanobind/ndarray.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/pair.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>
#include <CLI/CLI.hpp>

#include <cstdint>

#include "app/cli_options.h"
#include "arrays.h"
#include "bindings.h"
#include "core/error.h"
#include "core/image.h"
#include "options.h"

namespace lgtsim::python {

using namespace nb::literals;
using AnyArray = nb::ndarray<nb::ro, nb::device::cpu>;

namespace {

std::string DtypeName(const AnyArray& a) {
  const nb::dlpack::dtype t = a.dtype();
  const char* kind = t.code == uint8_t(nb::dlpack::dtype_code::Int)     ? "int"
                     : t.code == uint8_t(nb::dlpack::dtype_code::UInt)  ? "uint"
                     : t.code == uint8_t(nb::dlpack::dtype_code::Float) ? "float"
                                                                        : "other";
  return std::string(kind) + std::to_string(t.bits);
}

// The array's values as a cv::Mat of `depth` with `channels` (strides honoured).
template <class T>
cv::Mat CopyAs(const AnyArray& a, int cv_type, int channels) {
  const int rows = static_cast<int>(a.shape(0)), cols = static_cast<int>(a.shape(1));
  cv::Mat out(rows, cols, CV_MAKETYPE(cv_type, channels));
  const T* data = static_cast<const T*>(a.data());
  const int64_t s0 = a.stride(0), s1 = a.stride(1), s2 = a.ndim() == 3 ? a.stride(2) : 0;
  for (int y = 0; y < rows; ++y)
    for (int x = 0; x < cols; ++x)
      for (int c = 0; c < channels; ++c) {
        const T v = data[y * s0 + x * s1 + c * s2];
        if (cv_type == CV_8U) out.ptr<uint8_t>(y)[x * channels + c] = static_cast<uint8_t>(v);
        if (cv_type == CV_16U) out.ptr<uint16_t>(y)[x * channels + c] = static_cast<uint16_t>(v);
        if (cv_type == CV_32F) out.ptr<float>(y)[x * channels + c] = static_cast<float>(v);
      }
  return out;
}

bool Is(const AnyArray& a, nb::dlpack::dtype_code code, int bits) {
  return a.dtype().code == uint8_t(code) && a.dtype().bits == bits && a.dtype().lanes == 1;
}

cv::Mat ColorFromArray(const AnyArray& a, const std::string& color_space) {
  Require(a.ndim() == 3 && a.shape(2) == 3,
          "color: expected shape (H, W, 3), got " + std::to_string(a.ndim()) + " dimensions" +
              (a.ndim() == 3 ? " with " + std::to_string(a.shape(2)) + " channels" : ""));
  Require(a.shape(0) > 0 && a.shape(1) > 0, "color: empty image");
  Require(color_space.empty() || color_space == "srgb" || color_space == "linear",
          "color_space: expected 'srgb' or 'linear', got '" + color_space + "'");
  using Code = nb::dlpack::dtype_code;
  if (Is(a, Code::UInt, 8) || Is(a, Code::UInt, 16)) {
    Require(color_space != "linear",
            "color: " + DtypeName(a) +
                " values are sRGB-encoded (as image files hold them); for linear light "
                "give floats");
    return DecodeIntegerColor(Is(a, Code::UInt, 8) ? CopyAs<uint8_t>(a, CV_8U, 3)
                                                   : CopyAs<uint16_t>(a, CV_16U, 3));
  }
  cv::Mat c;
  if (Is(a, Code::Float, 32))
    c = CopyAs<float>(a, CV_32F, 3);
  else if (Is(a, Code::Float, 64))
    c = CopyAs<double>(a, CV_32F, 3);
  else
    throw Error("color: " + DtypeName(a) +
                " is not a colour type: give uint8 or uint16 (sRGB-encoded) or "
                "float32/float64 (linear, or color_space='srgb')");
  Require(cv::checkRange(c), "color: the array holds NaN or infinite values");
  return color_space == "srgb" ? SrgbToLinear(c) : c;
}

// The depth source's values as float32; integers as stored.
cv::Mat DepthValuesFromArray(const AnyArray& a, bool stated) {
  Require(a.ndim() == 2 || (a.ndim() == 3 && a.shape(2) == 1), "depth: expected shape (H, W)");
  Require(a.shape(0) > 0 && a.shape(1) > 0, "depth: empty image");
  using Code = nb::dlpack::dtype_code;
  if (Is(a, Code::Float, 32)) return CopyAs<float>(a, CV_32F, 1);
  if (Is(a, Code::Float, 64)) return CopyAs<double>(a, CV_32F, 1);
  const bool integer = Is(a, Code::UInt, 8) || Is(a, Code::UInt, 16) || Is(a, Code::Int, 32);
  Require(integer, "depth: " + DtypeName(a) +
                       " is not a depth type: give float32/float64, or integers with "
                       "depth_units or depth_kind");
  Require(stated, "depth: " + DtypeName(a) +
                      " integers have no unit: state them with depth_units ('m', 'mm') "
                      "or depth_kind ('disparity', 'inverse', 'diopters')");
  if (Is(a, Code::UInt, 8)) return CopyAs<uint8_t>(a, CV_32F, 1);
  if (Is(a, Code::UInt, 16)) return CopyAs<uint16_t>(a, CV_32F, 1);
  return CopyAs<int32_t>(a, CV_32F, 1);
}

// Scene keywords as the CLI's scene flags (depth_anchor=[(x, y, m), ...]
// repeats --depth-anchor; a pair or triple is written "a,b[,c]").
std::vector<std::string> SceneFlags(const nb::kwargs& kw, std::string& color_space) {
  std::vector<std::string> flags;
  auto text = [](const nb::handle& v) -> std::string {
    if (nb::isinstance<nb::float_>(v)) return ShortestText(nb::cast<double>(v));
    if (nb::isinstance<nb::tuple>(v) || nb::isinstance<nb::list>(v)) {
      std::string s;
      for (const nb::handle& x : v) s += (s.empty() ? "" : ",") + ShortestText(nb::cast<double>(x));
      return s;
    }
    return nb::cast<std::string>(nb::str(v));
  };
  for (const auto& [key, value] : kw) {
    const std::string k = nb::cast<std::string>(key);
    if (k == "color_space") {
      color_space = value.is_none() ? "" : nb::cast<std::string>(value);
      continue;
    }
    if (value.is_none()) continue;
    std::string flag = "--" + k;
    for (char& c : flag)
      if (c == '_') c = '-';
    if (k == "depth_anchor") {
      for (const nb::handle& anchor : value) flags.insert(flags.end(), {flag, text(anchor)});
      continue;
    }
    flags.insert(flags.end(), {flag, text(value)});
  }
  return flags;
}

cli::SceneArgs ParseSceneFlags(const std::vector<std::string>& flags) {
  cli::SceneArgs args;
  CLI::App app("scene");
  cli::AddSceneOptions(&app, args);
  std::vector<std::string> reversed(flags.rbegin(), flags.rend());
  try {
    app.parse(reversed);
  } catch (const CLI::ParseError& e) {
    throw Error(std::string("scene: ") + e.what());
  }
  return args;
}

}  // namespace

void BindScene(nb::module_& m) {
  nb::class_<RgbdScene>(
      m, "Scene",
      "An RGB-D scene. Scene(color, depth, focal_px=..., **scene options): color (H, W, 3) uint8/uint16 "
      "(sRGB-encoded, decoded as lgtsim decodes PNG) or float (linear, or color_space='srgb'); depth (H, W) "
      "the depth source's values, read as the CLI's scene options say: depth_kind ('metric' with depth_units "
      "'m' or 'mm', 'disparity' with baseline and doffs, 'inverse' with depth_scale_shift=(A, B) or "
      "depth_anchor=[(x, y, metres), (x, y, metres)], 'diopters'), depth_scale, invalid_depth, upscale; "
      "the focal length as focal_px, hfov, view_distance with pixel_pitch, or ppd. Or depth=None with "
      "distance=metres for a flat image. Properties: color (linear float32), depth (metres), focal_px, "
      "filled_pixels. Doubts about the input (a depth implausible for its units) are UserWarnings.")
      .def(
          "__init__",
          [](RgbdScene* s, const AnyArray& color, const std::optional<AnyArray>& depth,
             std::optional<double> focal_px, const nb::kwargs& kw) {
            std::string color_space;
            std::vector<std::string> flags = SceneFlags(kw, color_space);
            if (focal_px) flags.insert(flags.end(), {"--focal-px", ShortestText(*focal_px)});
            cli::SceneArgs args = ParseSceneFlags(flags);
            const cv::Mat c = ColorFromArray(color, color_space);
            cv::Mat values;
            if (depth) {
              const bool stated = !args.depth_units.empty() || args.depth_kind != "metric";
              values = DepthValuesFromArray(*depth, stated);
            } else {
              Require(args.flat_distance_m.has_value(),
                      "give depth (H, W), or distance=metres for a flat image");
              values = cv::Mat(c.size(), CV_32FC1, cv::Scalar(*args.flat_distance_m));
              args.flat_distance_m.reset();
            }
            RgbdScene built;
            SceneNotes notes;
            {
              nb::gil_scoped_release unlocked;
              built = cli::SceneFromValues(args, c, values, &notes);
            }
            if (!depth) notes.warnings.clear();          // a flat image's distance is as given, however far
            for (const std::string& w : notes.warnings)  // Python's warnings, as the CLI's on stderr
              if (PyErr_WarnEx(PyExc_UserWarning, ("lgtsim.Scene: " + w).c_str(), 1) != 0)
                throw nb::python_error();
            new (s) RgbdScene(std::move(built));
          },
          "color"_a, "depth"_a = nb::none(), "focal_px"_a = nb::none(), "options"_a)
      .def_prop_ro(
          "color", [](const RgbdScene& s) { return ToArray(s.color.clone()); }, nb::rv_policy::move)
      .def_prop_ro(
          "depth", [](const RgbdScene& s) { return ToArray(s.depth_m.clone()); }, nb::rv_policy::move)
      .def_ro("focal_px", &RgbdScene::focal_px)
      .def_ro("filled_pixels", &RgbdScene::filled_pixels)
      .def_prop_ro("width", &RgbdScene::width)
      .def_prop_ro("height", &RgbdScene::height);
  m.def(
      "_load_scene", [](const std::vector<std::string>& f) { return cli::LoadScene(ParseSceneFlags(f)); },
      "flags"_a, nb::call_guard<nb::gil_scoped_release>());
}

}  // namespace lgtsim::python
