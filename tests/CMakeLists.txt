find_package(Catch2 REQUIRED)
include(Catch)
# CULM_TEST_FILES: a reduced suite of the test files named (the sanitizer build of .ci/run);
# empty: every test_*.cpp.
set(CULM_TEST_FILES "" CACHE STRING "test_*.cpp files to build into culm_tests (empty: all)")
if(CULM_TEST_FILES)
  set(CULM_TEST_SOURCES "")
  foreach(f IN LISTS CULM_TEST_FILES)
    list(APPEND CULM_TEST_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/${f})
  endforeach()
else()
  file(GLOB CULM_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
endif()
add_executable(culm_tests catch_main.cpp ${CULM_TEST_SOURCES})
target_link_libraries(culm_tests PRIVATE culm::calib Catch2::Catch2)
target_compile_options(culm_tests PRIVATE ${CULM_WARNINGS})
target_compile_definitions(culm_tests PRIVATE
  CULM_SOURCE_DIR="${CMAKE_SOURCE_DIR}" CULM_BINARY="$<TARGET_FILE:culm>")
add_dependencies(culm_tests culm)
# sweeps over MPI ranks (test_calib_mpi.cpp): mpirun where CMake found MPI
if(CULM_HAS_MPI AND MPIEXEC_EXECUTABLE)
  target_compile_definitions(culm_tests PRIVATE CULM_MPIEXEC="${MPIEXEC_EXECUTABLE}")
endif()
# --warn NoTests: a ctest entry whose name matches no test case fails instead of passing empty
catch_discover_tests(culm_tests WORKING_DIRECTORY ${CMAKE_BINARY_DIR} EXTRA_ARGS --warn NoTests
  PROPERTIES ENVIRONMENT "OMP_NUM_THREADS=2")

# Backends agree: the same bending run with this build and a reference build (openmp),
# compared frame by frame to 1e-12 relative. setup.sh passes the reference when it exists.
set(CULM_REFERENCE_BINARY "" CACHE FILEPATH "culm binary of another backend to compare with")
if(CULM_REFERENCE_BINARY)
  add_test(NAME backends_agree_bend
    COMMAND ${CMAKE_COMMAND} -E env OMP_NUM_THREADS=2 bash -c
      "set -e; d=$(mktemp -d); '$<TARGET_FILE:culm>' bend '${CMAKE_SOURCE_DIR}/examples/node.toml' --quiet --out $d/this --set bending.speed=0.2 --set bending.settle_time=0.002 --set bending.stroke=0.002 >/dev/null; \
       '${CULM_REFERENCE_BINARY}' bend '${CMAKE_SOURCE_DIR}/examples/node.toml' --quiet --out $d/ref --set bending.speed=0.2 --set bending.settle_time=0.002 --set bending.stroke=0.002 >/dev/null; \
       /usr/bin/python3 '${CMAKE_SOURCE_DIR}/tools/compare_results.py' $d/this/result.h5 $d/ref/result.h5 --rtol 1e-12; rm -rf $d")
endif()

# examples/mesh-box.toml (STL bin and servo plunger) at a short setting: it runs and writes
# the meshes' series and frames
add_test(NAME example_mesh_box
  COMMAND ${CMAKE_COMMAND} -E env OMP_NUM_THREADS=2 bash -c
    "set -e; d=$(mktemp -d); '$<TARGET_FILE:culm>' run '${CMAKE_SOURCE_DIR}/examples/mesh-box.toml' --quiet --out $d/out --set simulation.duration=0.02 --set output.interval=0.01 >/dev/null; \
     h5ls -r $d/out/result.h5 | grep -q '/series/plunger_servo_position'; h5ls -r $d/out/result.h5 | grep -q '/frames/000002/meshes/box/normal_load'; \
     grep -q 'Name=\"plunger\"' $d/out/result.xdmf; rm -rf $d")

# the bale examples (docs/bales.md 4): culm check sizes each, the full bale from bale-l's
# recipe, and bale-s runs 3 ms and is plotted
add_test(NAME examples_bale
  COMMAND ${CMAKE_COMMAND} -E env OMP_NUM_THREADS=2 bash ${CMAKE_CURRENT_SOURCE_DIR}/bale_examples.sh $<TARGET_FILE:culm>)

# tools/plot_curves.py marks F_B (the smoothed maximum), checked on a curve with a spike
add_test(NAME tools_plot_curves_marks_F_B
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/plot_check.py ${CMAKE_SOURCE_DIR}/tools/plot_curves.py)

# tools/replicate_study.py finds a known effect in every seed group of a synthetic screening
add_test(NAME tools_replicate_study_finds_a_known_effect
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/replicate_study_check.py ${CMAKE_SOURCE_DIR}/tools/replicate_study.py)

# The AVX-512 object (kernels/avx512.cpp) shares no symbol with the rest of the build.
if(TARGET culm_kernels_avx512)
  add_test(NAME avx512_object_symbols
    COMMAND ${CMAKE_COMMAND} -DNM=${CMAKE_NM} -DARCHIVE=$<TARGET_FILE:culm_kernels_avx512>
            -P ${CMAKE_CURRENT_SOURCE_DIR}/check_avx512_object.cmake)
endif()

# The documentation against the code (docs/deck-keys.md, docs/decks.md), the README's
# walkthrough as written, and an installed culm (docs/install.md).
add_test(NAME "deck keys: docs/deck-keys.md is what culm keys prints, docs/decks.md describes every key and no other"
  COMMAND bash ${CMAKE_SOURCE_DIR}/tests/deck_keys.sh $<TARGET_FILE:culm>)
add_test(NAME "README walkthrough: every command of its block runs as written"
  COMMAND bash ${CMAKE_SOURCE_DIR}/tests/readme_walkthrough.sh ${CMAKE_BINARY_DIR})
add_test(NAME "install: cmake --install gives a culm that runs from its prefix and finds its plot script"
  COMMAND bash ${CMAKE_SOURCE_DIR}/tests/install_check.sh ${CMAKE_BINARY_DIR})
