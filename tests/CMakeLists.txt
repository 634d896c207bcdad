include(GoogleTest)
find_package(Python3 REQUIRED COMPONENTS Interpreter)

# Fetches the scene (a no-op when the folder already holds it) before any test.
add_test(NAME fetch_motorcycle
         COMMAND Python3::Interpreter ${PROJECT_SOURCE_DIR}/scripts/fetch_motorcycle.py ${LGTSIM_SCENE_DIR})
set_tests_properties(fetch_motorcycle PROPERTIES FIXTURES_SETUP motorcycle TIMEOUT 300)

# lgtsim_test(NAME SOURCES...): a GoogleTest executable, each test its own
# ctest test, labelled `unit`. Tests of executables in LGTSIM_SANITIZE_TESTS
# also carry the label `sanitize`: the subset CI runs under ASan+UBSan
# (.ci/run). That label is set after discovery, by sanitize_labels.cmake
# below: gtest_discover_tests flattens PROPERTIES into one list, so a
# two-label value there ("unit;sanitize") would turn `sanitize` into a
# property name, and no escaping survives its build-time discovery.
# cli_test left the label when CI neared 30 minutes (2026-12-15): the
# bad-input campaign already runs the CLI under the sanitizers.
set(LGTSIM_SANITIZE_TESTS core_test lgt_test)
function(lgtsim_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE ${LGTSIM_TEST_LIBS} GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE LGTSIM_SCENE_DIR="${LGTSIM_SCENE_DIR}"
                                             LGTSIM_BINARY="$<TARGET_FILE:lgtsim>")
  add_dependencies(${name} lgtsim)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 TEST_LIST ${name}_TESTS
                       PROPERTIES FIXTURES_REQUIRED motorcycle LABELS unit)
endfunction()

set(LGTSIM_TEST_LIBS lgtsim_lgt)
lgtsim_test(core_test core_test.cpp)
lgtsim_test(spectacle_lens_test spectacle_lens_test.cpp)
lgtsim_test(lgt_test lgt_test.cpp)
lgtsim_test(cli_test cli_test.cpp)
target_link_libraries(cli_test PRIVATE lgtsim_cli)
lgtsim_test(validate_test validate_test.cpp)
target_link_libraries(validate_test PRIVATE lgtsim_validate lgtsim_experiments)
target_compile_definitions(validate_test PRIVATE LGTSIM_TESTS_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
lgtsim_test(raytrace_test raytrace_test.cpp)
target_link_libraries(raytrace_test PRIVATE lgtsim_raytrace lgtsim_validate)
lgtsim_test(calibration_test calibration_test.cpp)
target_link_libraries(calibration_test PRIVATE lgtsim_calibration lgtsim_validate lgtsim_experiments opencv_imgcodecs)
lgtsim_test(capture_nuisance_test capture_nuisance_test.cpp)
target_link_libraries(capture_nuisance_test PRIVATE lgtsim_calibration lgtsim_validate opencv_imgcodecs)
# The standard errors' coverage over noise seeds: ten seeds of each lens in
# the default suite, fifty (about 4 minutes) under the label `long`.
add_executable(calibration_coverage_test calibration_coverage_test.cpp)
target_link_libraries(calibration_coverage_test PRIVATE lgtsim_calibration lgtsim_validate GTest::gtest_main)
add_test(NAME CalibrationCoverage.TenSeeds COMMAND calibration_coverage_test --gtest_filter=CalibrationCoverage.TenSeeds)
set_tests_properties(CalibrationCoverage.TenSeeds PROPERTIES TIMEOUT 600 LABELS unit)
add_test(NAME CalibrationCoverage.FiftySeeds COMMAND calibration_coverage_test --gtest_filter=CalibrationCoverage.FiftySeeds)
set_tests_properties(CalibrationCoverage.FiftySeeds PROPERTIES TIMEOUT 1800 LABELS long)
lgtsim_test(model_budget_test model_budget_test.cpp)
target_link_libraries(model_budget_test PRIVATE lgtsim_validate)
lgtsim_test(eye_test eye_test.cpp)
target_link_libraries(eye_test PRIVATE lgtsim_validate lgtsim_cli)
lgtsim_test(footprint_test footprint_test.cpp)
target_link_libraries(footprint_test PRIVATE lgtsim_raytrace lgtsim_validate)
# The default against analytic answers: focus, shift, centroids, tilt.
lgtsim_test(physics_test physics_test.cpp)
target_link_libraries(physics_test PRIVATE lgtsim_validate)
# Higher-order aberrations; prysm (tests/python/prysm_psf.py) is the reference.
lgtsim_test(hoa_test hoa_test.cpp)
target_link_libraries(hoa_test PRIVATE lgtsim_raytrace lgtsim_validate)
target_compile_definitions(hoa_test PRIVATE LGTSIM_TESTS_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
lgtsim_test(diffraction_test diffraction_test.cpp)
target_link_libraries(diffraction_test PRIVATE lgtsim_validate)
target_compile_definitions(diffraction_test PRIVATE LGTSIM_TESTS_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
# lgtsim animate: its eye paths, and each frame of a PNG folder, an MP4
# (decoded by cv::VideoCapture) and a GIF against `render` of its eye.
lgtsim_test(animate_test animate_test.cpp)
target_link_libraries(animate_test PRIVATE lgtsim_cli opencv_videoio opencv_imgproc)

# Read by ctest after the discovered tests' include files (each sets NAME_TESTS).
set(_labels_script "")
foreach(_t IN LISTS LGTSIM_SANITIZE_TESTS)
  string(APPEND _labels_script "foreach(t IN LISTS ${_t}_TESTS)\n"
                               "  set_tests_properties(\"\${t}\" PROPERTIES LABELS \"unit;sanitize\")\n"
                               "endforeach()\n")
endforeach()
file(WRITE ${CMAKE_CURRENT_BINARY_DIR}/sanitize_labels.cmake "${_labels_script}")
set_property(DIRECTORY APPEND PROPERTY TEST_INCLUDE_FILES ${CMAKE_CURRENT_BINARY_DIR}/sanitize_labels.cmake)

# find_package(lgtsim) from another CMake project, against an install of this
# build into a temporary prefix.
add_test(NAME find_package_test
         COMMAND ${CMAKE_COMMAND} -DBUILD_DIR=${PROJECT_BINARY_DIR} -DSOURCE_DIR=${PROJECT_SOURCE_DIR}
                 -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/find_package_work -DCXX=${CMAKE_CXX_COMPILER}
                 -P ${CMAKE_CURRENT_SOURCE_DIR}/find_package_test.cmake)
set_tests_properties(find_package_test PROPERTIES TIMEOUT 600 LABELS install)

# The bad-input campaign (tests/bad_input/campaign.sh): every subcommand, each
# case refused with exit 2 and a message, no crash, hang or partial output.
# Two shards, each in its own folder, run side by side (half the wall time).
foreach(_k 1 2)
  add_test(NAME bad_input_campaign_${_k}of2
           COMMAND ${CMAKE_COMMAND} -E env CAMPAIGN_SHARD=${_k}/2
                   bash ${CMAKE_CURRENT_SOURCE_DIR}/bad_input/campaign.sh $<TARGET_FILE:lgtsim> ${LGTSIM_SCENE_DIR}
                   ${CMAKE_CURRENT_BINARY_DIR}/bad_input_work_${_k})
  set_tests_properties(bad_input_campaign_${_k}of2 PROPERTIES FIXTURES_REQUIRED motorcycle TIMEOUT 1800
                       LABELS "campaign;sanitize")
endforeach()

# The house limit: no library function over 150 lines (a brace-matching scan
# of core/ lgt/ raytrace/ validate/ calibration/ experiments/; under a second).
add_test(NAME function_length
         COMMAND Python3::Interpreter ${PROJECT_SOURCE_DIR}/scripts/check_function_length.py ${PROJECT_SOURCE_DIR})
set_tests_properties(function_length PROPERTIES TIMEOUT 60 LABELS lint)
# The tree stays as .clang-format has it (scripts/format.sh rewrites it):
# lists the files that differ and fails if any do.
add_test(NAME clang_format COMMAND bash ${PROJECT_SOURCE_DIR}/scripts/format.sh --check)
set_tests_properties(clang_format PROPERTIES TIMEOUT 120 LABELS lint)

# The Python package (pytest, tests/python): against the CLI bit for bit, its
# refusals, threads and the GIL. It imports the package from the build tree.
if(LGTSIM_PYTHON)
  add_test(NAME python_package
           COMMAND ${Python_EXECUTABLE} -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/python)
  set_tests_properties(python_package PROPERTIES FIXTURES_REQUIRED motorcycle TIMEOUT 900 LABELS python
                       ENVIRONMENT "PYTHONPATH=${CMAKE_BINARY_DIR}/python;LGTSIM_EXE=$<TARGET_FILE:lgtsim>;LGTSIM_SCENE_DIR=${LGTSIM_SCENE_DIR}")
  # Defocus against an independent renderer, Mitsuba 3's thin-lens camera
  # (tests/reference): each method's image against Mitsuba's (about 45 s).
  add_test(NAME mitsuba_defocus
           COMMAND ${Python_EXECUTABLE} -m pytest -q -s -p no:cacheprovider
                   ${CMAKE_CURRENT_SOURCE_DIR}/reference/test_mitsuba_defocus.py)
  set_tests_properties(mitsuba_defocus PROPERTIES TIMEOUT 600 LABELS "python;reference"
                       ENVIRONMENT "PYTHONPATH=${CMAKE_BINARY_DIR}/python")
  # The thin-lens reference suite (tests/reference/suite.py, its Mitsuba
  # renders cached in tests/reference/data/suite.npz): the default, the
  # layered baseline and the exact trace on 5 scenes x 6 blurs x 2 pupils,
  # the table printed (about 2 minutes; Mitsuba is not run).
  add_test(NAME mitsuba_suite
           COMMAND ${Python_EXECUTABLE} -m pytest -q -s -rxX -p no:cacheprovider
                   ${CMAKE_CURRENT_SOURCE_DIR}/reference/test_mitsuba_suite.py)
  set_tests_properties(mitsuba_suite PROPERTIES TIMEOUT 600 LABELS "python;reference"
                       ENVIRONMENT "PYTHONPATH=${CMAKE_BINARY_DIR}/python")
endif()

# Every output format the CLI writes, read by numpy, PIL, tifffile, imageio and
# OpenCV where installed (tests/outputs): the readers docs/outputs.md names
# read the same pixels; the MP4 and GIF decode at their size and frame rate.
add_test(NAME output_readers
         COMMAND Python3::Interpreter -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/outputs)
set_tests_properties(output_readers PROPERTIES FIXTURES_REQUIRED motorcycle TIMEOUT 300 LABELS python
                     ENVIRONMENT "LGTSIM_EXE=$<TARGET_FILE:lgtsim>;LGTSIM_SCENE_DIR=${LGTSIM_SCENE_DIR}")

# `pip install .` in a fresh virtual environment (tests/pip_install): the
# build requirements of pyproject.toml from PyPI, the module compiled again
# (through ccache when it is on PATH: a few minutes after a build, 15 or more
# cold on 2 cores), then `import lgtsim` and a render from the venv.
add_test(NAME pip_install_fresh_venv
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/pip_install/fresh_venv.sh ${PROJECT_SOURCE_DIR}
                 ${CMAKE_CURRENT_BINARY_DIR}/pip_install_work ${LGTSIM_SCENE_DIR})
set_tests_properties(pip_install_fresh_venv PROPERTIES FIXTURES_REQUIRED motorcycle TIMEOUT 3600
                     LABELS "python;pip;long")

# The README's commands (tests/readme/readme_smoke.py): every ```bash and
# ```python block runs in a fresh folder with this build and the test scene,
# except the setup commands (marked `<!-- smoke: skip -->`; CI runs them).
add_test(NAME readme_smoke
         COMMAND Python3::Interpreter ${CMAKE_CURRENT_SOURCE_DIR}/readme/readme_smoke.py ${PROJECT_SOURCE_DIR}/README.md
                 ${CMAKE_BINARY_DIR} ${LGTSIM_SCENE_DIR} ${CMAKE_CURRENT_BINARY_DIR}/readme_work)
set_tests_properties(readme_smoke PROPERTIES FIXTURES_REQUIRED motorcycle TIMEOUT 600 LABELS "python;docs")

# lgtsim view (app/viewer/, built when Boost is found): the session without
# the network (viewer_test: messages, frames, coalescing, 1,000 random
# messages, memory over 10,000 frames), and the real browser test
# (tests/viewer/test_viewer.py: Playwright driving Debian's headless Chromium
# against `lgtsim view`; it writes the README's screenshot to
# LGTSIM_VIEWER_SCREENSHOT).
if(TARGET lgtsim_viewer)
  lgtsim_test(viewer_test viewer_test.cpp)
  target_link_libraries(viewer_test PRIVATE lgtsim_viewer)
  add_test(NAME viewer_browser
           COMMAND Python3::Interpreter -m pytest -q -s -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/viewer)
  set_tests_properties(viewer_browser PROPERTIES FIXTURES_REQUIRED motorcycle TIMEOUT 300 LABELS browser
                       ENVIRONMENT "LGTSIM_EXE=$<TARGET_FILE:lgtsim>;LGTSIM_SCENE_DIR=${LGTSIM_SCENE_DIR};LGTSIM_VIEWER_SCREENSHOT=${CMAKE_CURRENT_BINARY_DIR}/viewer.png")
endif()
