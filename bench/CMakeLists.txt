# Google Benchmark microbenchmarks, run by hand (not by ctest):
#   build/bench/lgt_bench --benchmark_min_time=1
add_executable(lgt_bench lgt_bench.cpp)
target_link_libraries(lgt_bench PRIVATE lgtsim_lgt benchmark::benchmark)
target_compile_definitions(lgt_bench PRIVATE LGTSIM_SCENE_DIR="${LGTSIM_SCENE_DIR}")

# The viewer's frame loop, serial against pipelined, run by hand:
#   build/bench/viewer_bench [SCENE_DIR] [SECONDS_PER_RUN] [UPSCALE] [ROUNDS]
if(TARGET lgtsim_viewer)
  add_executable(viewer_bench viewer_bench.cpp)
  target_link_libraries(viewer_bench PRIVATE lgtsim_viewer)
  target_compile_definitions(viewer_bench PRIVATE LGTSIM_SCENE_DIR="${LGTSIM_SCENE_DIR}")
endif()

# The cost model (view/cost_budget.h) against measured one-thread renders, run by hand:
#   build/bench/cost_model_check --json reports/data/cost_model.json --md reports/cost_model.md
add_executable(cost_model_check cost_model_check.cpp)
target_link_libraries(cost_model_check PRIVATE lgtsim_view)
target_compile_definitions(cost_model_check PRIVATE LGTSIM_SCENE_DIR="${LGTSIM_SCENE_DIR}")
