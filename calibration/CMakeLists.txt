find_package(OpenCV REQUIRED COMPONENTS core imgproc video)
# table2_fit: the calibration as validate's Table 2 fitter (a callback), so the
# calibration links validate and validate does not link the calibration.
add_library(lgtsim_calibration fiducials.cpp jpeg_colour.cpp lens_calibration.cpp table2_fit.cpp)
target_link_libraries(lgtsim_calibration PUBLIC lgtsim_core lgtsim_validate Ceres::ceres nlohmann_json::nlohmann_json opencv_video)
