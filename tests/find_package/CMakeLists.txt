# A tiny project outside lgtsim that uses an installed lgtsim through
# find_package (tests/find_package_test.cmake builds and runs it).
cmake_minimum_required(VERSION 3.22)
project(lgtsim_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 20)
find_package(lgtsim 0.1 REQUIRED)
add_executable(consumer main.cpp)
target_link_libraries(consumer PRIVATE lgtsim::lgt)
