# install() and export rules: `cmake --install BUILD --prefix P` puts the
# lgtsim executable in P/bin, the libraries in P/lib, their headers in
# P/include/lgtsim/<module>/ (included as "core/scene.h", as inside the
# project), and a package config in P/lib/cmake/lgtsim, so that another CMake
# project can
#   find_package(lgtsim REQUIRED)
#   target_link_libraries(app PRIVATE lgtsim::lgt)
# Every library target of every module folder is exported, as lgtsim::<name>
# with the lgtsim_ prefix dropped (lgtsim_core -> lgtsim::core); a new module
# needs no edit here. tests/find_package_test.cmake checks it.
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

set(LGTSIM_INSTALL_INCLUDEDIR "${CMAKE_INSTALL_INCLUDEDIR}/lgtsim")
set(LGTSIM_INSTALL_CMAKEDIR "${CMAKE_INSTALL_LIBDIR}/cmake/lgtsim")

get_property(_lgtsim_dirs DIRECTORY "${PROJECT_SOURCE_DIR}" PROPERTY SUBDIRECTORIES)
set(_lgtsim_libs "")
foreach(_dir IN LISTS _lgtsim_dirs)
  file(RELATIVE_PATH _rel "${PROJECT_SOURCE_DIR}" "${_dir}")
  if(_rel STREQUAL "tests" OR _rel STREQUAL "bench")
    continue()
  endif()
  get_property(_targets DIRECTORY "${_dir}" PROPERTY BUILDSYSTEM_TARGETS)
  foreach(_t IN LISTS _targets)
    get_target_property(_type ${_t} TYPE)
    if(_type MATCHES "^(STATIC|SHARED|OBJECT)_LIBRARY$")
      list(APPEND _lgtsim_libs ${_t})
      string(REGEX REPLACE "^lgtsim_" "" _export_name ${_t})
      set_target_properties(${_t} PROPERTIES EXPORT_NAME ${_export_name})
    endif()
  endforeach()
  install(DIRECTORY "${_dir}/" DESTINATION "${LGTSIM_INSTALL_INCLUDEDIR}/${_rel}"
          FILES_MATCHING PATTERN "*.h")
endforeach()

# The sources include "core/...": the build tree's root, the install's
# include/lgtsim.
target_include_directories(lgtsim_core PUBLIC $<INSTALL_INTERFACE:${LGTSIM_INSTALL_INCLUDEDIR}>)
if(LGTSIM_SANITIZE)
  # A consumer of sanitized static libraries links the sanitizer runtimes.
  target_link_options(lgtsim_core INTERFACE $<INSTALL_INTERFACE:-fsanitize=address,undefined>)
endif()

install(TARGETS ${_lgtsim_libs} EXPORT lgtsimTargets
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
        RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(TARGETS lgtsim RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(EXPORT lgtsimTargets NAMESPACE lgtsim:: DESTINATION "${LGTSIM_INSTALL_CMAKEDIR}")

configure_package_config_file("${CMAKE_CURRENT_LIST_DIR}/lgtsimConfig.cmake.in"
                              "${PROJECT_BINARY_DIR}/lgtsimConfig.cmake"
                              INSTALL_DESTINATION "${LGTSIM_INSTALL_CMAKEDIR}")
write_basic_package_version_file("${PROJECT_BINARY_DIR}/lgtsimConfigVersion.cmake"
                                 COMPATIBILITY SameMinorVersion)
install(FILES "${PROJECT_BINARY_DIR}/lgtsimConfig.cmake" "${PROJECT_BINARY_DIR}/lgtsimConfigVersion.cmake"
        DESTINATION "${LGTSIM_INSTALL_CMAKEDIR}")
