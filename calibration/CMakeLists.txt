find_package(OpenCV REQUIRED COMPONENTS core imgproc video)
add_library(lgtsim_calibration fiducials.cpp lens_calibration.cpp)
target_link_libraries(lgtsim_calibration PUBLIC lgtsim_core Ceres::ceres nlohmann_json::nlohmann_json opencv_video)
