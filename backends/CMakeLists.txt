# The execution layer: one INTERFACE target, culm::backend, carrying the chosen backend.
add_library(culm_backend INTERFACE)
add_library(culm::backend ALIAS culm_backend)
target_include_directories(culm_backend INTERFACE
  ${CMAKE_SOURCE_DIR} ${CMAKE_BINARY_DIR}/generated)

if(CULM_BACKEND STREQUAL "serial")
  set(CULM_BACKEND_ID 0)
elseif(CULM_BACKEND STREQUAL "openmp")
  set(CULM_BACKEND_ID 1)
  find_package(OpenMP REQUIRED)
  # omp_env.c sets libgomp's wait policy before libgomp reads it: its constructor must run
  # first, so it is named after libgomp among the needed libraries (cli/main.cpp checks
  # that it did, and otherwise restarts the program with the policy set)
  add_library(culm_omp_env SHARED omp_env.c)
  target_link_libraries(culm_backend INTERFACE OpenMP::OpenMP_CXX culm_omp_env)
elseif(CULM_BACKEND STREQUAL "kokkos")
  set(CULM_BACKEND_ID 2)
  find_package(Kokkos REQUIRED)
  # Debian's Kokkos package points at a wrong include folder: find the real one.
  find_path(CULM_KOKKOS_INCLUDE Kokkos_Core.hpp
    HINTS ${Kokkos_INCLUDE_DIRS} /usr/include/trilinos /usr/include /usr/local/include
    PATH_SUFFIXES trilinos kokkos)
  if(NOT CULM_KOKKOS_INCLUDE)
    message(FATAL_ERROR "Kokkos_Core.hpp not found; set CULM_KOKKOS_INCLUDE")
  endif()
  target_include_directories(culm_backend SYSTEM INTERFACE ${CULM_KOKKOS_INCLUDE})
  if(TARGET Kokkos::kokkos)
    target_link_libraries(culm_backend INTERFACE Kokkos::kokkos)
  else()
    target_link_libraries(culm_backend INTERFACE ${Kokkos_LIBRARIES})
  endif()
  find_package(OpenMP)
  if(OpenMP_CXX_FOUND)
    # host-side orchestration (calibration workers) may still use threads
    target_link_libraries(culm_backend INTERFACE OpenMP::OpenMP_CXX)
  endif()
else()
  message(FATAL_ERROR "CULM_BACKEND must be serial, openmp or kokkos, not '${CULM_BACKEND}'")
endif()

configure_file(${CMAKE_CURRENT_SOURCE_DIR}/config.hpp.in
  ${CMAKE_BINARY_DIR}/generated/culm/config.hpp @ONLY)
message(STATUS "culm backend: ${CULM_BACKEND}")
