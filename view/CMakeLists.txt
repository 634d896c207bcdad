# The layer between the science (lgt, raytrace) and the front ends (the CLI,
# Python, the viewer): what a render is asked for, checked and resolved once.
add_library(lgtsim_view cost_budget.cpp held_renderer.cpp lca_render.cpp parameters.cpp)
target_link_libraries(lgtsim_view PUBLIC lgtsim_lgt lgtsim_raytrace)
