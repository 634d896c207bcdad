#include "options.h"

#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <cmath>
#include <deque>

#include "core/error.h"

namespace lgtsim::python {

using namespace nb::literals;

std::string Keyword(const std::string& field_name) {
  std::string k = field_name;
  for (char& c : k)
    if (c == '-') c = '_';
  return k;
}

namespace {

// Names and docs the bound properties point to for the module's life.
const char* Keep(const std::string& text) {
  static std::deque<std::string> kept;
  return kept.emplace_back(text).c_str();
}

// A Python value as its field's text: numbers as their shortest round-trip
// text (the double the CLI reads from that text), strings as given.
std::string ValueText(const std::string& name, const nb::handle& v) {
  if (nb::isinstance<nb::bool_>(v)) throw Error(Keyword(name) + ": expected a number or text, got a bool");
  if (nb::isinstance<nb::str>(v)) return nb::cast<std::string>(v);
  if (PyIndex_Check(v.ptr())) return nb::cast<std::string>(nb::str(nb::int_(v)));  // int, numpy integers
  if (nb::hasattr(v, "__float__"))
    return ShortestText(nb::cast<double>(nb::float_(v)));  // float, numpy floats
  throw Error(Keyword(name) + ": expected a number or text, got " +
              nb::cast<std::string>(nb::str(v.type().attr("__name__"))));
}

template <class Args>
nb::object FieldValue(const Field<Args>& f, const Args& args) {
  return std::visit(
      [&](auto member) -> nb::object {
        const auto& v = args.*member;
        using Value = std::decay_t<decltype(v)>;
        if constexpr (std::is_same_v<Value, std::string>)
          return nb::str(v.c_str());
        else if constexpr (std::is_same_v<Value, double>)
          return nb::float_(v);
        else
          return v ? nb::object(nb::float_(*v)) : nb::none();
      },
      f.member);
}

template <class Args>
std::string KnownKeywords(const std::vector<const std::vector<Field<Args>>*>& tables) {
  std::string list;
  for (const auto* table : tables)
    for (const Field<Args>& f : *table) list += (list.empty() ? "" : ", ") + Keyword(f.name);
  return list;
}

// The fields set away from their defaults, in table order.
template <class Args>
std::vector<std::pair<const Field<Args>*, std::string>> Changed(
    const Args& args, const std::vector<const std::vector<Field<Args>>*>& tables) {
  std::vector<std::pair<const Field<Args>*, std::string>> out;
  for (const auto* table : tables)
    for (const Field<Args>& f : *table) {
      const std::optional<std::string> text = FieldText(f, args);
      if (text && text != FieldText(f, Args{})) out.emplace_back(&f, *text);
    }
  return out;
}

nb::list FieldList(const auto& fields, const auto& defaults) {
  nb::list out;
  for (const auto& f : fields) {
    nb::dict d;
    d["name"] = f.name;
    d["keyword"] = Keyword(f.name);
    d["flag"] = "--" + f.name;
    d["group"] = f.group;
    d["help"] = f.help;
    d["default"] = FieldValue(f, defaults);
    d["unit"] = f.check.unit;
    using Kind = FieldCheck::Kind;
    if (f.check.kind == Kind::kRange || f.check.kind == Kind::kWholeRange ||
        f.check.kind == Kind::kNumberOrAuto || f.check.kind == Kind::kCountOrAuto)
      d["range"] = nb::make_tuple(f.check.lo, f.check.hi);
    if (f.check.kind == Kind::kChoice) d["choices"] = f.check.choices;
    out.append(d);
  }
  return out;
}

// One class over a field set: keywords in, a read-only property per field,
// flags(), replace(), ==, repr.
template <class Args, class Check>
void BindFieldClass(nb::module_& m, const char* name, const char* doc,
                    std::vector<const std::vector<Field<Args>>*> tables, Check check) {
  nb::class_<Args> cls(m, name, doc);
  cls.def("__init__",
          [tables, check](Args* self, const nb::kwargs& kw) {
            Args a;
            SetFromKeywords(a, kw, tables);
            check(a);
            new (self) Args(std::move(a));
          })
      .def(
          "replace",
          [tables, check](const Args& self, const nb::kwargs& kw) {
            Args a = self;
            SetFromKeywords(a, kw, tables);
            check(a);
            return a;
          },
          "A copy with the given fields changed (None: back to the default).")
      .def(
          "flags",
          [tables](const Args& self) {
            std::vector<std::string> out;
            for (const auto& [f, text] : Changed(self, tables)) out.insert(out.end(), {"--" + f->name, text});
            return out;
          },
          "The same values as lgtsim command-line flags (the fields away from their defaults).")
      .def("__eq__",
           [tables](const Args& a, const Args& b) {
             for (const auto* t : tables)
               for (const auto& f : *t)
                 if (FieldText(f, a) != FieldText(f, b)) return false;
             return true;
           })
      .def("__repr__", [tables, name](const Args& self) {
        std::string s = std::string(name) + "(";
        bool first = true;
        for (const auto& [f, text] : Changed(self, tables)) {
          s += (first ? "" : ", ") + Keyword(f->name) + "=" +
               nb::cast<std::string>(nb::repr(FieldValue(*f, self)));
          first = false;
        }
        return s + ")";
      });
  for (const auto* table : tables)
    for (const Field<Args>& f : *table)
      cls.def_prop_ro(
          Keep(Keyword(f.name)), [&f](const Args& a) { return FieldValue(f, a); },
          Keep(f.help + " (" + f.group + ")"));
}

}  // namespace

template <class Args>
void SetFromKeywords(Args& args, const nb::kwargs& kwargs,
                     const std::vector<const std::vector<Field<Args>>*>& tables) {
  for (const auto& [key, value] : kwargs) {
    const std::string keyword = nb::cast<std::string>(key);
    std::string name = keyword;
    for (char& c : name)
      if (c == '_') c = '-';
    const Field<Args>* f = nullptr;
    for (const auto* table : tables)
      if (!f) f = FindField(*table, name);
    Require(f != nullptr, "unknown option '" + keyword + "' (options: " + KnownKeywords(tables) + ")");
    if (value.is_none())
      ResetField(*f, args);
    else
      SetField(*f, args, ValueText(f->name, value));
  }
}
template void SetFromKeywords(EyeArgs&, const nb::kwargs&,
                              const std::vector<const std::vector<Field<EyeArgs>>*>&);
template void SetFromKeywords(RenderArgs&, const nb::kwargs&,
                              const std::vector<const std::vector<Field<RenderArgs>>*>&);

nb::dict NotesDict(const Eye& e, const cli::EyeNotes& n) {
  nb::dict d;
  d["pupil_mm"] = e.pupil_mm;
  d["accommodation_D"] = e.accommodation_D;
  if (n.focus) {
    d["focus_target_D"] = n.focus->target_D;
    d["accommodation_needed_D"] = n.focus->needed_D;
    d["target_defocus_D"] = n.focus->target_defocus_D;
    d["target_reached"] = n.focus->reached();
  }
  if (n.requested_accommodation_D) {
    d["accommodation_requested_D"] = *n.requested_accommodation_D;
    d["accommodation_clamped"] = n.accommodation_clamped;
  }
  if (n.auto_pupil_mm) d["auto_pupil_mm"] = *n.auto_pupil_mm;
  d["warnings"] = n.warnings;
  return d;
}

nb::object ToPython(const nlohmann::json& j) {
  switch (j.type()) {
    case nlohmann::json::value_t::null: return nb::none();
    case nlohmann::json::value_t::boolean: return nb::bool_(j.get<bool>());
    case nlohmann::json::value_t::number_integer: return nb::int_(j.get<long long>());
    case nlohmann::json::value_t::number_unsigned: return nb::int_(j.get<unsigned long long>());
    case nlohmann::json::value_t::number_float: return nb::float_(j.get<double>());
    case nlohmann::json::value_t::string: return nb::str(j.get_ref<const std::string&>().c_str());
    case nlohmann::json::value_t::array: {
      nb::list l;
      for (const auto& v : j) l.append(ToPython(v));
      return l;
    }
    default: {
      nb::dict d;
      for (const auto& [k, v] : j.items()) d[k.c_str()] = ToPython(v);
      return d;
    }
  }
}

void BindOptions(nb::module_& m) {
  BindFieldClass<EyeArgs>(
      m, "Eye",
      "The simulated eye, by keyword: the CLI's eye options (``lgtsim render --help``, group Eye; "
      "``lgtsim.fields('eye')``). Powers in diopters (paper sign: + is myopia for sphere; rx and wearing "
      "take "
      "the clinical form \"SPH CYL x AXIS\"), the pupil in mm or \"auto\", distances in metres. Raises "
      "ValueError as the CLI refuses a value.",
      {&EyeFields()}, [](const EyeArgs& a) { cli::MakeEye(a); });
  BindFieldClass<RenderArgs>(
      m, "RenderOptions",
      "The render model and budget, by keyword: the CLI's Model and Budget options (planes, rays, gather, "
      "lattice, plane_merge, border, mix, crop, max_seconds, max_memory; ``lgtsim.fields('model')``).",
      {&ModelFields(), &BudgetFields()}, [](const RenderArgs&) {});
  m.def(
      "fields",
      [](const std::string& which) {
        if (which == "eye") return FieldList(EyeFields(), EyeArgs{});
        if (which == "model") return FieldList(ModelFields(), RenderArgs{});
        if (which == "budget") return FieldList(BudgetFields(), RenderArgs{});
        throw Error("fields: expected 'eye', 'model' or 'budget', got '" + which + "'");
      },
      "which"_a,
      "The table the CLI's flags, these keywords and the viewer's message keys are made from: a dict per "
      "field "
      "(name, keyword, flag, group, help, default, unit, range or choices).");
}

}  // namespace lgtsim::python
