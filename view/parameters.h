// What a user asks of a view, as one table of fields: the eye (EyeArgs) and
// the render model (RenderArgs), each field with its name, unit, range,
// default and help text. Every front end is made from these tables: the
// CLI's flags (app/cli_options.h adds one option per field), Python's
// keywords (lgtsim.Eye, lgtsim.Renderer) and the viewer's message keys and
// controls, so a new eye parameter is one row here plus its physics where
// the eye is resolved. A value is checked by its field's FieldCheck wherever
// it comes from, with the same message. Like Mitsuba's Properties and
// pbrt's ParameterDictionary, values arrive as text or numbers by name; unlike
// them, the table is the one place that says which names exist.
#pragma once
#include <optional>
#include <string>
#include <variant>
#include <vector>

#include "core/pupil.h"
#include "lgt/footprint_gather.h"

namespace lgtsim {

// Physical ranges of the values: a value outside is refused before any work,
// with the range in the message.
inline constexpr double kMaxPowerD = 30;          // |sphere|, |cylinder|, trial lens powers
inline constexpr double kMaxAccommodationD = 20;  // accommodation and its amplitude
inline constexpr double kMinPupilMm = 0.5, kMaxPupilMm = 12;
inline constexpr double kMinFocusM = 0.05;      // 20 D
inline constexpr double kMaxVertexMm = 30;      // spectacles sit 0 (contact lens) to ~20 mm from the cornea
inline constexpr double kDefaultVertexMm = 12;  // the usual spectacle vertex distance

// The eye as asked for: unresolved (app/cli_options.h's MakeEye resolves it).
struct EyeArgs {
  std::optional<double> sphere, cylinder, axis;
  std::string rx;
  std::string pupil = "4";  // mm, or "auto" (Watson & Yellott 2012 from --luminance)
  std::optional<double> luminance_cd_m2;
  double adapting_field_deg = 60;
  std::optional<double> focus_m, amplitude_D, age, accommodation_D;
  std::string zernike;                  // OSA/ANSI Zernike file or preset name
  std::string wearing;                  // a worn correction "SPH CYL x AXIS"
  double vertex_mm = kDefaultVertexMm;  // its vertex distance (0: contact lens)
};

// The render model as asked for (MakeRenderSettings resolves it), and the
// budget a render must fit (view/cost_budget.h).
struct RenderArgs {
  std::string planes = "14", rays = "314";  // a count, or "auto"
  std::string mix = "linear", crop;
  std::string gather = "footprint", lattice = "auto", border = "clamp";
  double plane_merge = kPlaneMergePx;
  double max_seconds = 300, max_memory_gb = 8;
};

// How a field's value is checked. Text is what a user typed or a number's
// shortest round-trip form.
struct FieldCheck {
  enum class Kind { kAny, kRange, kWholeRange, kNumberOrAuto, kCountOrAuto, kChoice, kNonEmpty };
  Kind kind = Kind::kAny;
  double lo = 0, hi = 0;
  std::string unit;
  std::vector<std::string> choices;
  // Empty when `text` is acceptable, else why not ("1e+20 is outside -30..30 D").
  std::string Why(const std::string& text) const;
  // For help texts: "[-30..30 D]", "[linear|encoded]".
  std::string Description() const;
};
FieldCheck InRangeCheck(double lo, double hi, const std::string& unit);
FieldCheck WholeRangeCheck(long long lo, long long hi, const std::string& unit = "");
FieldCheck NumberOrAutoCheck(double lo, double hi, const std::string& unit);
FieldCheck CountOrAutoCheck(long long lo, long long hi);
FieldCheck ChoiceCheck(std::vector<std::string> choices);

// Where a field's value lives in its Args struct.
template <class Args>
using FieldMember = std::variant<std::optional<double> Args::*, double Args::*, std::string Args::*>;

template <class Args>
struct Field {
  std::string name;   // "vertex-mm": the flag --vertex-mm, Python's vertex_mm, the viewer's "vertex-mm"
  std::string group;  // "Eye", "Model", "Budget"
  FieldMember<Args> member;
  FieldCheck check;
  std::string help;
  bool show_default = false;  // the help prints the default
};

// The eye's fields (group "Eye").
const std::vector<Field<EyeArgs>>& EyeFields();
// The render model's fields (group "Model"): planes, rays, mix, crop,
// gather, lattice, plane-merge, border.
const std::vector<Field<RenderArgs>>& ModelFields();
// The budget (group "Budget"): max-seconds, max-memory. The CLI's and
// Python's, not the viewer's (a page must not raise the server's budget).
const std::vector<Field<RenderArgs>>& BudgetFields();

// The field named `name` in `fields`, or null.
template <class Args>
const Field<Args>* FindField(const std::vector<Field<Args>>& fields, const std::string& name) {
  for (const Field<Args>& f : fields)
    if (f.name == name) return &f;
  return nullptr;
}

// Sets `f` in `args` from text (a number as its shortest round-trip text),
// checked by f.check; throws lgtsim::Error "NAME: why" when it is refused.
template <class Args>
void SetField(const Field<Args>& f, Args& args, const std::string& text);
// Back to the default (Args{}'s value).
template <class Args>
void ResetField(const Field<Args>& f, Args& args);
// The value as text: nullopt when an optional is unset.
template <class Args>
std::optional<std::string> FieldText(const Field<Args>& f, const Args& args);

// The shortest text that reads back as `v` (0.1 stays "0.1").
std::string ShortestText(double v);

}  // namespace lgtsim
