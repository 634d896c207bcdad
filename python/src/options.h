// lgtsim.Eye and lgtsim.RenderOptions: the eye's and the render model's
// fields (view/parameters.h) as typed Python objects, one keyword and one
// read-only property per field, each value checked by its field as the CLI
// checks its flag. Also the conversions the other bindings share: keywords
// to a field set, the eye's notes and JSON as Python values.
#pragma once
#include <nanobind/nanobind.h>
#include <nlohmann/json.hpp>

#include <vector>

#include "app/cli_options.h"
#include "view/parameters.h"

namespace lgtsim::python {

namespace nb = nanobind;

// Python's name of a field: "vertex-mm" -> "vertex_mm".
std::string Keyword(const std::string& field_name);

// `args` with each keyword of `kwargs` set on the field of that name among
// `tables` (None: the default); throws lgtsim::Error naming an unknown keyword
// and the known ones, or a value its field refuses.
template <class Args>
void SetFromKeywords(Args& args, const nb::kwargs& kwargs,
                     const std::vector<const std::vector<Field<Args>>*>& tables);

// The eye's notes (accommodation, focus, pupil, warnings) as a dict.
nb::dict NotesDict(const Eye& eye, const cli::EyeNotes& notes);
// A JSON value as the Python value json.loads would give.
nb::object ToPython(const nlohmann::json& j);

void BindOptions(nb::module_& m);  // Eye, RenderOptions, fields()

}  // namespace lgtsim::python
