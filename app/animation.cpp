#include "app/animation.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <optional>
#include <sstream>

#include "core/error.h"

namespace lgtsim::cli {

namespace {

std::optional<double> NumberIn(const std::string& text) {
  double v = 0;
  const char* end = text.data() + text.size();
  const auto [ptr, ec] = std::from_chars(text.data(), end, v);
  if (ec != std::errc() || ptr != end || !std::isfinite(v)) return std::nullopt;
  return v;
}

const std::string* ValueOf(const EyeFlags& flags, const std::string& flag) {
  for (const auto& [f, v] : flags)
    if (f == flag) return &v;
  return nullptr;
}

// Frames along [0, 1] of the path, each the base with `flag` set to value(t).
template <class ValueAt>
std::vector<EyeFlags> Path(const EyeFlags& base, const std::string& flag, int frames, ValueAt value_at) {
  Require(frames >= 1 && frames <= kMaxFrames,
          "--frames must be 1.." + std::to_string(kMaxFrames) + ", got " + std::to_string(frames));
  std::vector<EyeFlags> out;
  out.reserve(frames);
  for (int k = 0; k < frames; ++k)
    out.push_back(WithFlag(base, flag, ShortestText(value_at(PathFraction(k, frames)))));
  return out;
}

double Lerp(double a, double b, double t) { return t >= 1 ? b : a + (b - a) * t; }

// The eye options' flags, for checking the keys of a keyframe.
struct EyeFlagNames {
  EyeArgs args;
  CLI::App app{"eye"};
  EyeFlagNames() { AddEyeOptions(&app, args); }
  bool Has(const std::string& flag) const { return app.get_option_no_throw(flag) != nullptr; }
  std::string List() const {
    std::string s;
    for (const CLI::Option* o : app.get_options())
      if (o->get_name().rfind("--", 0) == 0 && o->get_name() != "--help")
        s += (s.empty() ? "" : ", ") + o->get_name().substr(2);
    return s;
  }
};

// One keyframe's eye values as flag -> JSON value (a number or text).
std::vector<std::pair<std::string, nlohmann::json>> KeyframeValues(const nlohmann::json& key, bool first,
                                                                   const std::string& where) {
  Require(key.is_object(),
          where + ": a keyframe is a JSON object of eye flags and values, got " + key.dump());
  static const EyeFlagNames names;
  std::vector<std::pair<std::string, nlohmann::json>> values;
  for (const auto& [name, value] : key.items()) {
    if (name == "frames" || name == "seconds") {
      Require(!first, where + ": the first keyframe is frame 0 and takes no '" + name + "'");
      continue;
    }
    std::string flag = "--" + name;
    for (char& c : flag)
      if (c == '_') c = '-';
    Require(names.Has(flag), where + ": unknown key '" + name +
                                 "' (keys are the eye flags without their dashes: " + names.List() + ")");
    Require(value.is_number() || value.is_string(),
            where + ": '" + name + "' must be a number or text, got " + value.dump());
    if (value.is_number())
      Require(std::isfinite(value.get<double>()), where + ": '" + name + "' is not finite");
    values.emplace_back(flag, value);
  }
  return values;
}

// The frames from the previous keyframe to this one: "frames" or "seconds".
int SegmentFrames(const nlohmann::json& key, double fps, const std::string& where) {
  const bool has_frames = key.contains("frames"), has_seconds = key.contains("seconds");
  Require(has_frames != has_seconds, where + ": give \"frames\" (a count) or \"seconds\", one of them");
  const nlohmann::json& v = has_frames ? key["frames"] : key["seconds"];
  Require(v.is_number() && std::isfinite(v.get<double>()),
          where + ": '" + (has_frames ? "frames" : "seconds") + "' must be a number, got " + v.dump());
  const double x = v.get<double>();
  const double n = has_frames ? x : std::round(x * fps);
  Require(n >= 1 && n <= kMaxFrames && (!has_frames || x == std::floor(x)),
          where + ": " +
              (has_frames ? "\"frames\": " + v.dump()
                          : "\"seconds\": " + v.dump() + " at " + ShortestText(fps) + " fps") +
              " must make a whole number of frames in 1.." + std::to_string(kMaxFrames));
  return static_cast<int>(n);
}

std::string Text(const nlohmann::json& v) {
  return v.is_number() ? ShortestText(v.get<double>()) : v.get<std::string>();
}

// Appends the frames of one segment (m = 1..n) from `state` to the keyframe's `values`; returns the end
// state.
EyeFlags AppendSegment(const EyeFlags& state,
                       const std::vector<std::pair<std::string, nlohmann::json>>& values, int n,
                       const std::string& where, std::vector<EyeFlags>& out) {
  for (const auto& [flag, v] : values) {
    const std::string* start = ValueOf(state, flag);
    Require(!v.is_number() || start, where + ": '" + flag.substr(2) +
                                         "' has no earlier value to move from: give it in the first keyframe "
                                         "(or on the command line)");
  }
  for (int m = 1; m <= n; ++m) {
    const double t = static_cast<double>(m) / n;
    EyeFlags frame = state;
    for (const auto& [flag, v] : values) {
      const std::string* start = ValueOf(state, flag);
      const std::optional<double> a = start ? NumberIn(*start) : std::nullopt;
      if (v.is_number() && a)
        frame = WithFlag(frame, flag, ShortestText(Lerp(*a, v.get<double>(), t)));
      else if (m == n)  // text, or a number after text: it changes at the keyframe
        frame = WithFlag(frame, flag, Text(v));
    }
    out.push_back(frame);
  }
  return out.back();
}

}  // namespace

EyeFlags WithFlag(EyeFlags flags, const std::string& flag, const std::string& value) {
  for (auto& [f, v] : flags)
    if (f == flag) {
      v = value;
      return flags;
    }
  flags.emplace_back(flag, value);
  return flags;
}

std::vector<std::string> FlagList(const EyeFlags& flags) {
  std::vector<std::string> out;
  for (const auto& [f, v] : flags) out.push_back(f), out.push_back(v);
  return out;
}

std::string ShortestText(double v) {
  char buffer[64];
  const auto [ptr, ec] = std::to_chars(buffer, buffer + sizeof buffer, v);
  return std::string(buffer, ptr);
}

EyeArgs ParseEyeFlags(const EyeFlags& flags, const std::string& where) {
  EyeArgs args;
  CLI::App app("eye");
  AddEyeOptions(&app, args);
  const std::vector<std::string> list = FlagList(flags);
  std::vector<std::string> reversed(list.rbegin(), list.rend());  // CLI11 takes them reversed
  try {
    app.parse(reversed);
  } catch (const CLI::ParseError& e) {
    throw Error(where + ": " + e.what());
  }
  return args;
}

double PathFraction(int k, int n) { return n <= 1 ? 0.0 : static_cast<double>(k) / (n - 1); }

std::vector<EyeFlags> AccommodationSweep(const EyeFlags& base, double amplitude_D, int frames) {
  Require(std::isfinite(amplitude_D) && amplitude_D >= 0, "the amplitude must be >= 0 D");
  return Path(base, "--accommodation", frames, [&](double t) { return Lerp(0, amplitude_D, t); });
}

std::vector<EyeFlags> FocusPull(const EyeFlags& base, double from_m, double to_m, int frames) {
  Require(std::isfinite(from_m) && std::isfinite(to_m) && from_m >= kMinFocusM && to_m >= kMinFocusM,
          "the focus pull's distances must be finite and at least " + ShortestText(kMinFocusM) + " m, got " +
              ShortestText(from_m) + " and " + ShortestText(to_m) + " m");
  const double from_D = 1 / from_m, to_D = 1 / to_m;
  return Path(base, "--focus", frames, [&](double t) { return t >= 1 ? to_m : 1 / Lerp(from_D, to_D, t); });
}

std::vector<EyeFlags> PupilChange(const EyeFlags& base, double from_mm, double to_mm, int frames) {
  return Path(base, "--pupil", frames, [&](double t) { return Lerp(from_mm, to_mm, t); });
}

std::vector<EyeFlags> KeyframePath(const EyeFlags& base, const nlohmann::json& doc, double fps,
                                   const std::string& source) {
  const nlohmann::json& list = doc.is_object() && doc.contains("keyframes") ? doc["keyframes"] : doc;
  Require(list.is_array() && !list.empty(),
          source + ": expected {\"keyframes\": [...]} or a list of keyframes, with at least one");
  std::vector<EyeFlags> out;
  EyeFlags state = base;
  for (size_t i = 0; i < list.size(); ++i) {
    const std::string where = source + ": keyframe " + std::to_string(i + 1);
    const auto values = KeyframeValues(list[i], i == 0, where);
    if (i == 0) {
      for (const auto& [flag, v] : values) state = WithFlag(state, flag, Text(v));
      out.push_back(state);
    } else {
      const int n = SegmentFrames(list[i], fps, where);
      Require(out.size() + n <= static_cast<size_t>(kMaxFrames),
              where + ": the keyframes make more than " + std::to_string(kMaxFrames) + " frames");
      state = AppendSegment(state, values, n, where, out);
    }
    ParseEyeFlags(state, where);  // each keyframe's values in range: the frames between are too
  }
  return out;
}

std::pair<double, double> ParseNumberPair(const std::string& text, const std::string& flag) {
  const size_t colon = text.find(':');
  const std::optional<double> a = colon == std::string::npos ? std::nullopt : NumberIn(text.substr(0, colon));
  const std::optional<double> b =
      colon == std::string::npos ? std::nullopt : NumberIn(text.substr(colon + 1));
  Require(a && b, flag + " wants FROM:TO (two numbers), got '" + text + "'");
  return {*a, *b};
}

std::pair<cv::Point, cv::Point> ParsePixelPair(const std::string& text, cv::Size size,
                                               const std::string& flag) {
  std::string t = text;
  for (char& c : t)
    if (c == ',' || c == ':') c = ' ';
  std::istringstream in(t);
  long long v[4];
  std::string rest;
  const bool ok = static_cast<bool>(in >> v[0] >> v[1] >> v[2] >> v[3]) && !(in >> rest) &&
                  std::count(text.begin(), text.end(), ':') == 1;
  Require(ok, flag + " wants X1,Y1:X2,Y2 (two pixels), got '" + text + "'");
  for (int i = 0; i < 4; i += 2)
    Require(v[i] >= 0 && v[i] < size.width && v[i + 1] >= 0 && v[i + 1] < size.height,
            flag + ": pixel " + std::to_string(v[i]) + "," + std::to_string(v[i + 1]) + " lies outside the " +
                std::to_string(size.width) + "x" + std::to_string(size.height) + " image");
  return {cv::Point(static_cast<int>(v[0]), static_cast<int>(v[1])),
          cv::Point(static_cast<int>(v[2]), static_cast<int>(v[3]))};
}

}  // namespace lgtsim::cli
