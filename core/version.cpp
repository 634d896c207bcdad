#include "core/version.h"

#ifndef LGTSIM_VERSION_STRING
#error "LGTSIM_VERSION_STRING must be defined by the build (core/CMakeLists.txt, from project(VERSION))"
#endif

namespace lgtsim {

const char* Version() { return LGTSIM_VERSION_STRING; }

}  // namespace lgtsim
