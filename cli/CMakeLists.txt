add_executable(culm main.cpp)
target_link_libraries(culm PRIVATE culm::calib CLI11::CLI11)
target_compile_options(culm PRIVATE ${CULM_WARNINGS})
