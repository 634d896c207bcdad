find_package(OpenCV REQUIRED COMPONENTS core imgproc video calib3d)
# libjpeg by hand for JPEG chroma as coded (jpeg_colour.h: OpenImageIO returns RGB only).
find_package(JPEG REQUIRED)
# The Ceres fit of a trial lens: validate for the chart layout and the
# Corrections it returns; no renderer.
add_library(lgtsim_calibration calibration_json.cpp camera_optics.cpp capture_checks.cpp error_budget.cpp fiducials.cpp
            fiducial_matching.cpp gain_fit.cpp images.cpp jpeg_colour.cpp lens_calibration.cpp magnification_fit.cpp
            solver.cpp vertex_fit.cpp)
target_link_libraries(lgtsim_calibration PUBLIC lgtsim_core lgtsim_validate Ceres::ceres nlohmann_json::nlohmann_json opencv_video opencv_calib3d
                      PRIVATE JPEG::JPEG)
