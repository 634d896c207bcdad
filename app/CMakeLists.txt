add_library(lgtsim_cli cli_options.cpp lca_render.cpp messages.cpp provenance.cpp render_job.cpp batch.cpp animation.cpp calibrate_job.cpp)
target_link_libraries(lgtsim_cli PUBLIC lgtsim_view lgtsim_lgt lgtsim_raytrace lgtsim_calibration CLI11::CLI11)

add_executable(lgtsim main.cpp cmd_render.cpp cmd_psf.cpp cmd_trace.cpp cmd_compare.cpp cmd_table2.cpp cmd_chart.cpp cmd_capture.cpp cmd_bench.cpp blur_sweep.cpp cmd_study.cpp cmd_batch.cpp)
target_link_libraries(lgtsim PRIVATE lgtsim_cli lgtsim_raytrace lgtsim_validate)
target_sources(lgtsim PRIVATE cmd_calibrate.cpp)
target_link_libraries(lgtsim PRIVATE lgtsim_calibration lgtsim_experiments)

# lgtsim animate: MP4 through FFmpeg's libavformat, libavcodec and libswscale
# (Debian's libavformat-dev, libavcodec-dev, libswscale-dev, libavutil-dev:
# already installed as dependencies of libopencv-dev, whose video writer wraps
# the same FFmpeg but cannot set the encoder's quality), GIFs through giflib
# (Debian's libgif-dev: one palette per frame, no transparency; see video_output.cpp).
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBAV REQUIRED IMPORTED_TARGET libavformat libavcodec libswscale libavutil)
find_package(GIF 5 REQUIRED)
target_sources(lgtsim PRIVATE cmd_animate.cpp video_output.cpp)
target_link_libraries(lgtsim PRIVATE PkgConfig::LIBAV GIF::GIF)

# lgtsim view (app/viewer/): needs Boost.Beast (header-only); without Boost the
# command is there and says so.
find_package(Boost 1.74 CONFIG QUIET)
if(Boost_FOUND)
  add_subdirectory(viewer)
  target_sources(lgtsim PRIVATE viewer/cmd_view.cpp)
  target_link_libraries(lgtsim PRIVATE lgtsim_viewer)
else()
  message(STATUS "lgtsim: Boost 1.74 not found: `lgtsim view` is not built (apt-get install libboost-dev)")
  target_sources(lgtsim PRIVATE viewer/cmd_view_missing.cpp)
endif()
