// The Python module lgtsim._lgtsim (nanobind): the library's scene, eye,
// renderer, tracer, PSF, metrics and calibration, with numpy float32 arrays in
// linear light. Each entry point makes the same library calls, in the same
// order, as the lgtsim command of the same name (app/cmd_*.cpp), so a result
// equals the CLI's bit for bit (tests/python/test_identity.py). Heavy calls
// release the GIL; lgtsim.Error messages become ValueError.
#include <nanobind/nanobind.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/pair.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/variant.h>
#include <nanobind/stl/vector.h>

#include <memory>

#include "arrays.h"
#include "bindings.h"
#include "core/error.h"
#include "options.h"

namespace nb = nanobind;

NB_MODULE(_lgtsim, m) {
  m.doc() =
      "lgtsim: simulated myopic, hyperopic and astigmatic vision of RGB-D scenes (light-gathering trees)";
  nb::register_exception_translator([](const std::exception_ptr& p, void*) {
    try {
      std::rethrow_exception(p);
    } catch (const lgtsim::Error& e) {
      PyErr_SetString(PyExc_ValueError, e.what());
    }
  });
  lgtsim::python::BindOptions(m);
  lgtsim::python::BindScene(m);
  lgtsim::python::BindRenderer(m);
  lgtsim::python::BindFunctions(m);
}
