# Google Benchmark microbenchmarks, run by hand (not by ctest):
#   build/bench/lgt_bench --benchmark_min_time=1
add_executable(lgt_bench lgt_bench.cpp)
target_link_libraries(lgt_bench PRIVATE lgtsim_lgt benchmark::benchmark)
target_compile_definitions(lgt_bench PRIVATE LGTSIM_SCENE_DIR="${LGTSIM_SCENE_DIR}")
