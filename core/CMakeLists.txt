# Data model and simulation: particle store, tables, geometries, step loop, decks, builders, output.
file(GLOB CULM_CORE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(culm_core STATIC ${CULM_CORE_SOURCES})
add_library(culm::core ALIAS culm_core)
target_link_libraries(culm_core PUBLIC culm::kernels toml11::toml11 Eigen3::Eigen
  ${HDF5_C_LIBRARIES})
target_include_directories(culm_core SYSTEM PUBLIC ${HDF5_C_INCLUDE_DIRS})
target_compile_options(culm_core PRIVATE ${CULM_WARNINGS})
add_dependencies(culm_core culm_git_hash)
target_include_directories(culm_core PRIVATE ${CMAKE_BINARY_DIR}/generated)
