add_library(lgtsim_validate metrics.cpp report_io.cpp chart.cpp wave_psf.cpp capture.cpp table2.cpp)
target_link_libraries(lgtsim_validate PUBLIC lgtsim_lgt opencv_imgcodecs nlohmann_json::nlohmann_json)
