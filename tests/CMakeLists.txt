find_package(Catch2 REQUIRED)
include(Catch)
file(GLOB CULM_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
add_executable(culm_tests catch_main.cpp ${CULM_TEST_SOURCES})
target_link_libraries(culm_tests PRIVATE culm::calib Catch2::Catch2)
target_compile_options(culm_tests PRIVATE ${CULM_WARNINGS})
target_compile_definitions(culm_tests PRIVATE
  CULM_SOURCE_DIR="${CMAKE_SOURCE_DIR}" CULM_BINARY="$<TARGET_FILE:culm>")
add_dependencies(culm_tests culm)
catch_discover_tests(culm_tests WORKING_DIRECTORY ${CMAKE_BINARY_DIR}
  PROPERTIES ENVIRONMENT "OMP_NUM_THREADS=2")
