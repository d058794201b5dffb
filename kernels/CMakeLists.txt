# Backend-neutral functors and stateless laws: header-only.
add_library(culm_kernels INTERFACE)
add_library(culm::kernels ALIAS culm_kernels)
target_link_libraries(culm_kernels INTERFACE culm::backend)
