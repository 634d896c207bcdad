# Experiments built on the whole toolkit: Table 2 (the tree against the
# modelled or photographed lens captures, corrections fitted by the calibration).
add_library(lgtsim_experiments table2.cpp)
target_link_libraries(lgtsim_experiments PUBLIC lgtsim_lgt lgtsim_validate lgtsim_calibration)
