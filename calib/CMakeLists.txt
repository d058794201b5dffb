# Designs, effect analysis, steepest ascent, run orchestration, reports. Uses core as a library.
file(GLOB CULM_CALIB_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(culm_calib STATIC ${CULM_CALIB_SOURCES})
add_library(culm::calib ALIAS culm_calib)
find_package(Threads REQUIRED)
target_link_libraries(culm_calib PUBLIC culm::core Boost::boost Threads::Threads)
target_compile_options(culm_calib PRIVATE ${CULM_WARNINGS})
