#include "view/parameters.h"

#include <charconv>
#include <cmath>
#include <cstdlib>
#include <sstream>

#include "core/error.h"
#include "core/number_text.h"

namespace lgtsim {

namespace {

// The whole text as a double (strtod: a subnormal such as 1e-320 reads
// without an error); false when it is not a number.
bool ReadNumber(const std::string& text, double& v) {
  if (text.empty()) return false;
  char* end = nullptr;
  v = std::strtod(text.c_str(), &end);
  return end == text.c_str() + text.size();
}

std::string RangeText(const FieldCheck& c) {
  const bool whole = c.kind == FieldCheck::Kind::kWholeRange || c.kind == FieldCheck::Kind::kCountOrAuto;
  const std::string lo = whole ? std::to_string(static_cast<long long>(c.lo)) : NumberText(c.lo);
  const std::string hi = whole ? std::to_string(static_cast<long long>(c.hi)) : NumberText(c.hi);
  return lo + ".." + hi + (c.unit.empty() ? "" : " " + c.unit);
}

std::string WhyNotWhole(const FieldCheck& c, const std::string& text) {
  long long v = 0;
  const char* end = text.data() + text.size();
  const auto [ptr, ec] = std::from_chars(text.data() + (!text.empty() && text[0] == '+'), end, v);
  if (ec == std::errc::result_out_of_range) return text + " is outside " + RangeText(c);
  if (ec != std::errc() || ptr != end || text.empty()) return "'" + text + "' is not a whole number";
  if (v < c.lo || v > c.hi) return text + " is outside " + RangeText(c);
  return {};
}

std::string WhyNotInRange(const FieldCheck& c, const std::string& text) {
  double v = 0;
  if (!ReadNumber(text, v)) return "'" + text + "' is not a number";
  if (!(v >= c.lo && v <= c.hi)) return text + " is outside " + RangeText(c);
  return {};
}

}  // namespace

std::string FieldCheck::Why(const std::string& text) const {
  switch (kind) {
    case Kind::kAny: return {};
    case Kind::kRange: return WhyNotInRange(*this, text);
    case Kind::kWholeRange: return WhyNotWhole(*this, text);
    case Kind::kNumberOrAuto: {
      double v = 0;
      if (text == "auto" || !ReadNumber(text, v)) return {};  // the field's own parser names it
      const std::string why = WhyNotInRange(*this, text);
      return why.empty() ? why : why + " (or 'auto')";
    }
    case Kind::kCountOrAuto: {
      if (text == "auto") return {};
      const std::string why = WhyNotWhole(*this, text);
      return why.empty() ? why : why + " (or 'auto')";
    }
    case Kind::kChoice: {
      std::string list;
      for (const std::string& c : choices) {
        if (c == text) return {};
        list += (list.empty() ? "" : ", ") + c;
      }
      return "'" + text + "' is not one of " + list;
    }
    case Kind::kNonEmpty:
      return text.find_first_not_of(" \t") == std::string::npos ? "an empty value (give one, or leave it out)"
                                                                : "";
  }
  return {};
}

std::string FieldCheck::Description() const {
  switch (kind) {
    case Kind::kRange:
    case Kind::kWholeRange: return "[" + RangeText(*this) + "]";
    case Kind::kNumberOrAuto:
    case Kind::kCountOrAuto: return "[" + RangeText(*this) + " or auto]";
    case Kind::kChoice: {
      std::string list;
      for (const std::string& c : choices) list += (list.empty() ? "" : "|") + c;
      return "[" + list + "]";
    }
    default: return {};
  }
}

FieldCheck InRangeCheck(double lo, double hi, const std::string& unit) {
  return {FieldCheck::Kind::kRange, lo, hi, unit, {}};
}
FieldCheck WholeRangeCheck(long long lo, long long hi, const std::string& unit) {
  return {FieldCheck::Kind::kWholeRange, static_cast<double>(lo), static_cast<double>(hi), unit, {}};
}
FieldCheck NumberOrAutoCheck(double lo, double hi, const std::string& unit) {
  return {FieldCheck::Kind::kNumberOrAuto, lo, hi, unit, {}};
}
FieldCheck CountOrAutoCheck(long long lo, long long hi) {
  return {FieldCheck::Kind::kCountOrAuto, static_cast<double>(lo), static_cast<double>(hi), "", {}};
}
FieldCheck ChoiceCheck(std::vector<std::string> choices) {
  return {FieldCheck::Kind::kChoice, 0, 0, "", std::move(choices)};
}

std::string ShortestText(double v) {
  char buf[40];
  const auto [end, ec] = std::to_chars(buf, buf + sizeof buf, v);
  return ec == std::errc() ? std::string(buf, end) : NumberText(v);
}

const std::vector<Field<EyeArgs>>& EyeFields() {
  using E = EyeArgs;
  static const std::vector<Field<EyeArgs>> fields = {
      {"sphere", "Eye", &E::sphere, InRangeCheck(-kMaxPowerD, kMaxPowerD, "D"),
       "refractive error S in diopters, paper sign (+ myopia) [default: 0]"},
      {"cylinder", "Eye", &E::cylinder, InRangeCheck(-kMaxPowerD, kMaxPowerD, "D"),
       "cylinder C in diopters, extra power along axis+90 [default: 0]"},
      {"axis", "Eye", &E::axis, InRangeCheck(0, 180, "degrees"),
       "cylinder axis phi in degrees, 0..180, counter-clockwise on screen as the wearer sees it [default: "
       "0]"},
      {"rx",
       "Eye",
       &E::rx,
       {},
       "spectacle prescription \"SPH CYL x AXIS\" (clinical sign, plus or minus cylinder, axis by ISO 8429 "
       "as "
       "written on a prescription: seen facing the wearer, so the wearer's view has phi = 180 - AXIS); "
       "instead "
       "of --sphere/--cylinder/--axis"},
      {"zernike",
       "Eye",
       &E::zernike,
       {},
       "OSA/ANSI Zernike coefficients, a file ('pupil_mm D', then 'j c_um' lines) or a preset (young: the "
       "mean "
       "young eye's spherical aberration; keratoconus: vertical coma), rescaled to --pupil (Schwiegerling "
       "2002): the second order gives the refraction (instead of --rx/--sphere), the higher orders bend each "
       "pupil ray by the wavefront's gradient"},
      {"pupil", "Eye", &E::pupil, NumberOrAutoCheck(kMinPupilMm, kMaxPupilMm, "mm"),
       "pupil diameter in mm, or 'auto': Watson & Yellott's (2012) unified formula from --luminance, "
       "--adapting-field and --age",
       true},
      {"luminance", "Eye", &E::luminance_cd_m2, InRangeCheck(1e-6, 1e9, "cd/m^2"),
       "adapting luminance in cd/m^2, for --pupil auto"},
      {"adapting-field", "Eye", &E::adapting_field_deg, InRangeCheck(0.1, 180, "degrees"),
       "diameter in degrees of the adapting field seen by both eyes, for --pupil auto", true},
      {"focus", "Eye", &E::focus_m, InRangeCheck(kMinFocusM, 1e9, "m"),
       "focus (accommodate) at this distance in metres: a = clamp(1/d - (S + C/2), 0, amplitude) [default: "
       "relaxed eye, a = 0]"},
      {"accommodation", "Eye", &E::accommodation_D, InRangeCheck(0, kMaxAccommodationD, "D"),
       "accommodation in diopters, instead of --focus"},
      {"amplitude", "Eye", &E::amplitude_D, InRangeCheck(0, kMaxAccommodationD, "D"),
       "amplitude of accommodation in diopters [default: unlimited]"},
      {"age", "Eye", &E::age, InRangeCheck(0, 120, "years"),
       "age in years: amplitude = 18.5 - 0.3 * age (Hofstetter)"},
      {"wearing",
       "Eye",
       &E::wearing,
       {FieldCheck::Kind::kNonEmpty},
       "a worn correction \"SPH CYL x AXIS\" as prescribed (clinical axis): the eye sees through it, with "
       "its "
       "effective power F/(1 - vF) and spectacle magnification 1/(1 - vF) per meridian"},
      {"vertex-mm", "Eye", &E::vertex_mm, InRangeCheck(0, kMaxVertexMm, "mm"),
       "vertex distance of --wearing in mm (0: a contact lens)", true},
  };
  return fields;
}

const std::vector<Field<RenderArgs>>& ModelFields() {
  using R = RenderArgs;
  static const std::vector<Field<RenderArgs>> fields = {
      {"planes", "Model", &R::planes, CountOrAutoCheck(1, 255),
       "depth planes, evenly spaced in diopters, or 'auto': the fewest that keep the blur-size error under "
       "0.25 px",
       true},
      {"rays", "Model", &R::rays, CountOrAutoCheck(1, kMaxPupilRays),
       "pupil-grid rays requested; the closest square-grid count is used (314 -> 317); or 'auto': the fewest "
       "whose cells lie at most 0.2 px apart at the scene's largest blur",
       true},
      {"mix", "Model", &R::mix, ChoiceCheck({"linear", "encoded"}),
       "mix colours in linear light, or in sRGB-encoded values (the paper, literally)", true},
      {"crop", "Model", &R::crop, {}, "render only the window X,Y,W,H (pixels) of the full view"},
      {"gather", "Model", &R::gather, ChoiceCheck({"footprint", "tree"}),
       "footprint: pupil cells as beams over box-filtered planes, clean at any blur for a bounded cost (the "
       "default); tree: the paper's light-gathering tree of --rays point rays, equal to 'trace --sampling "
       "grid'",
       true},
      {"lattice", "Model", &R::lattice, CountOrAutoCheck(1, 64),
       "footprint gather: pupil lattice radius in cells (1-64), or 'auto': cells at most 2 px apart at the "
       "largest blur, 3 to 4",
       true},
      {"plane-merge", "Model", &R::plane_merge, InRangeCheck(0, 8, "px"),
       "footprint gather: a beam sees consecutive planes through which its footprint moves by at most this "
       "times 2^floor(log2 w) pixels (w: the plane's widest footprint; at least this / 8) as one plane (0-8; "
       "0 = every plane on its own)",
       true},
      {"border", "Model", &R::border, ChoiceCheck({"clamp", "mirror", "crop"}),
       "what lies beyond the image: clamp (repeat the edge), mirror, or crop (write only the pixels that do "
       "not depend on the border rule)",
       true},
  };
  return fields;
}

const std::vector<Field<RenderArgs>>& BudgetFields() {
  using R = RenderArgs;
  static const std::vector<Field<RenderArgs>> fields = {
      {"max-seconds", "Budget", &R::max_seconds, InRangeCheck(1, 1e7, "s"),
       "refuse, before any work, a render estimated to take longer (view/cost_budget.h)", true},
      {"max-memory", "Budget", &R::max_memory_gb, InRangeCheck(0.1, 1e4, "GB"),
       "refuse, before any work, a render estimated to need more (GB)", true},
  };
  return fields;
}

template <class Args>
void SetField(const Field<Args>& f, Args& args, const std::string& text) {
  if (const std::string why = f.check.Why(text); !why.empty()) throw Error("--" + f.name + ": " + why);
  std::visit(
      [&](auto member) {
        using Value = std::decay_t<decltype(args.*member)>;
        if constexpr (std::is_same_v<Value, std::string>) {
          args.*member = text;
        } else {
          double v = 0;
          Require(ReadNumber(text, v), "--" + f.name + ": '" + text + "' is not a number");
          args.*member = v;
        }
      },
      f.member);
}

template <class Args>
void ResetField(const Field<Args>& f, Args& args) {
  std::visit([&](auto member) { args.*member = Args{}.*member; }, f.member);
}

template <class Args>
std::optional<std::string> FieldText(const Field<Args>& f, const Args& args) {
  return std::visit(
      [&](auto member) -> std::optional<std::string> {
        const auto& v = args.*member;
        using Value = std::decay_t<decltype(v)>;
        if constexpr (std::is_same_v<Value, std::string>)
          return v;
        else if constexpr (std::is_same_v<Value, double>)
          return ShortestText(v);
        else
          return v ? std::optional(ShortestText(*v)) : std::nullopt;
      },
      f.member);
}

template void SetField(const Field<EyeArgs>&, EyeArgs&, const std::string&);
template void SetField(const Field<RenderArgs>&, RenderArgs&, const std::string&);
template void ResetField(const Field<EyeArgs>&, EyeArgs&);
template void ResetField(const Field<RenderArgs>&, RenderArgs&);
template std::optional<std::string> FieldText(const Field<EyeArgs>&, const EyeArgs&);
template std::optional<std::string> FieldText(const Field<RenderArgs>&, const RenderArgs&);

}  // namespace lgtsim
