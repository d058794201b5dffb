# Throughput benchmarks: built with the project, never run as tests.
file(GLOB CULM_BENCH_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
foreach(src ${CULM_BENCH_SOURCES})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE culm::calib)
  target_compile_options(${name} PRIVATE ${CULM_WARNINGS})
endforeach()
# the triad measures the bandwidth at 1 and 2 threads whatever culm's own backend is
find_package(OpenMP REQUIRED)
target_link_libraries(triad PRIVATE OpenMP::OpenMP_CXX)
# the core probe runs one pinned thread per CPU
find_package(Threads REQUIRED)
target_link_libraries(cores PRIVATE Threads::Threads)
