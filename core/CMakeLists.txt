add_library(lgtsim_core error.cpp image.cpp scene.cpp scene_values.cpp eye.cpp pupil.cpp pupil_model.cpp planes.cpp spectacle_lens.cpp worn_lens.cpp chromatic_eye.cpp zernike.cpp)
target_sources(lgtsim_core PRIVATE text_io.cpp version.cpp sha256.cpp threads.cpp)
# The version's one home is project(lgtsim VERSION ...) in the top CMakeLists.txt.
set_source_files_properties(version.cpp PROPERTIES COMPILE_DEFINITIONS LGTSIM_VERSION_STRING="${PROJECT_VERSION}")
target_include_directories(lgtsim_core PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}>)
target_link_libraries(lgtsim_core PUBLIC opencv_core opencv_imgproc OpenImageIO::OpenImageIO TBB::tbb nlohmann_json::nlohmann_json)
