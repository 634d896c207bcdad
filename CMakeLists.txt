cmake_minimum_required(VERSION 3.22)
project(lgtsim VERSION 0.1 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_FLAGS_RELEASE "-O3 -DNDEBUG")
option(LGTSIM_NATIVE "Tune for this CPU (-march=native)" ON)
if(LGTSIM_NATIVE)
  add_compile_options(-march=native)
endif()
add_compile_options(-Wall -Wextra)
# No fused multiply-add contraction: the scalar and SIMD gathers (and the ray
# tracer) then round identically, so crops and packets never change a pixel.
add_compile_options(-ffp-contract=off)

find_package(OpenCV REQUIRED COMPONENTS core imgproc)
find_package(OpenImageIO REQUIRED)
find_package(TBB REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json REQUIRED)
find_package(embree 3 REQUIRED)
find_package(Ceres REQUIRED)
find_package(GTest REQUIRED)
find_package(benchmark REQUIRED)

# The Motorcycle scene the tests and the bench read: the shared data folder's
# copy when it is there, else data/motorcycle, which scripts/fetch_motorcycle.py
# fills (the ctest fixture `fetch_motorcycle` runs it before the tests).
set(LGTSIM_SHARED_DATA "${PROJECT_SOURCE_DIR}/../shared/data" CACHE PATH
    "shared test data folder, used when it holds middlebury2014-motorcycle-quarter")
set(LGTSIM_SCENE "" CACHE PATH "Motorcycle scene folder for tests and bench (empty: shared data if present, else data/motorcycle)")
if(LGTSIM_SCENE)
  set(LGTSIM_SCENE_DIR "${LGTSIM_SCENE}")
elseif(EXISTS "${LGTSIM_SHARED_DATA}/middlebury2014-motorcycle-quarter/im0.png")
  set(LGTSIM_SCENE_DIR "${LGTSIM_SHARED_DATA}/middlebury2014-motorcycle-quarter")
else()
  set(LGTSIM_SCENE_DIR "${PROJECT_SOURCE_DIR}/data/motorcycle")
endif()
message(STATUS "lgtsim: test scene ${LGTSIM_SCENE_DIR}")

enable_testing()
add_subdirectory(core)
add_subdirectory(lgt)
add_subdirectory(raytrace)
add_subdirectory(validate)
add_subdirectory(calibration)
add_subdirectory(app)
add_subdirectory(bench)
add_subdirectory(tests)
