add_library(lgtsim_lgt light_gathering_tree.cpp footprint_gather.cpp point_spread.cpp render.cpp layered_convolution.cpp model_budget.cpp diffraction.cpp)
target_link_libraries(lgtsim_lgt PUBLIC lgtsim_core)
