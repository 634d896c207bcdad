add_library(lgtsim_lgt tree_build.cpp packed_tree.cpp tree_gather.cpp footprint_lattice.cpp footprint_rays.cpp footprint_pyramid.cpp footprint_kernels.cpp point_spread.cpp render.cpp layered_convolution.cpp model_budget.cpp diffraction.cpp)
target_link_libraries(lgtsim_lgt PUBLIC lgtsim_core)
