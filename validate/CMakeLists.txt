# The lens-capture model and what judges it (metrics, chart, corrections):
# core only, no renderer (Table 2, which needs the tree, is experiments/).
add_library(lgtsim_validate metrics.cpp chart.cpp wave_psf.cpp capture.cpp corrections.cpp)
target_link_libraries(lgtsim_validate PUBLIC lgtsim_core opencv_imgcodecs nlohmann_json::nlohmann_json)
