# The Python package lgtsim: the nanobind module lgtsim._lgtsim plus the pure
# Python lgtsim/__init__.py. Built into ${CMAKE_BINARY_DIR}/python/lgtsim, so
# the tests import it from the build tree; `pip install .` (scikit-build-core,
# pyproject.toml) installs the component `python`.
execute_process(COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
                OUTPUT_VARIABLE nanobind_ROOT OUTPUT_STRIP_TRAILING_WHITESPACE RESULT_VARIABLE nb_rc)
if(NOT nb_rc EQUAL 0)
  message(FATAL_ERROR "LGTSIM_PYTHON needs nanobind for ${Python_EXECUTABLE}: python3 -m pip install nanobind")
endif()
find_package(nanobind CONFIG REQUIRED)

set(LGTSIM_PY_DIR "${CMAKE_BINARY_DIR}/python/lgtsim")
nanobind_add_module(_lgtsim NB_STATIC src/module.cpp src/bindings.cpp src/arrays.cpp src/options.cpp src/scene.cpp)
target_link_libraries(_lgtsim PRIVATE lgtsim_cli lgtsim_validate lgtsim_calibration)
target_include_directories(_lgtsim PRIVATE "${PROJECT_SOURCE_DIR}")
set_target_properties(_lgtsim PROPERTIES LIBRARY_OUTPUT_DIRECTORY "${LGTSIM_PY_DIR}")
# Warnings of our own code only: nanobind's headers are not ours.
target_compile_options(_lgtsim PRIVATE -Wno-unused-parameter)

file(GLOB LGTSIM_PY_SOURCES CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/lgtsim/*.py")
foreach(src ${LGTSIM_PY_SOURCES})
  get_filename_component(name "${src}" NAME)
  configure_file("${src}" "${LGTSIM_PY_DIR}/${name}" COPYONLY)
endforeach()

nanobind_add_stub(_lgtsim_stub MODULE lgtsim._lgtsim OUTPUT "${LGTSIM_PY_DIR}/_lgtsim.pyi"
                  PYTHON_PATH "${CMAKE_BINARY_DIR}/python" DEPENDS _lgtsim MARKER_FILE "${LGTSIM_PY_DIR}/py.typed")

install(TARGETS _lgtsim LIBRARY DESTINATION lgtsim COMPONENT python)
install(FILES "${LGTSIM_PY_DIR}/_lgtsim.pyi" "${LGTSIM_PY_DIR}/py.typed" DESTINATION lgtsim COMPONENT python)
