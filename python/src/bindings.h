// The parts of the lgtsim Python module, one binding function each.
#pragma once
#include <nanobind/nanobind.h>

namespace lgtsim::python {
void BindScene(nanobind::module_& m);      // lgtsim.Scene, load_scene
void BindRenderer(nanobind::module_& m);   // lgtsim.Renderer: the persistent renderer
void BindFunctions(nanobind::module_& m);  // trace, psf, compare, calibrate, read/write_image, threads
}  // namespace lgtsim::python
