// The lgtsim version: one home, CMake's project(lgtsim VERSION ...), passed to
// core/version.cpp as a compile definition. `lgtsim --version`, the sidecar
// JSON of every output and the Python package report it.
#pragma once

namespace lgtsim {

// "MAJOR.MINOR[.PATCH]" as CMake's project() states it.
const char* Version();

}  // namespace lgtsim
