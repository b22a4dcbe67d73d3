# The compiled parts for firmware: the C API built for one exported observer (piezo_uio_add_c_api,
# cmake/piezo_uioCApi.cmake, the function the installed package offers), the replay and the step
# benchmark. Enabled by -DPIEZO_UIO_BUILD_C_API=ON with -DPIEZO_UIO_PARAMS_HEADER=/path/observer_params.hpp
# (from `piezo-uio export-header`; its scalar, float or double, is read from it).
# The Cortex-M4F and qemu builds are made by tools/firmware_check.sh (cross compilers, not CMake).
set(PIEZO_UIO_PARAMS_HEADER "" CACHE FILEPATH "Parameter header written by piezo-uio export-header")
if(NOT PIEZO_UIO_PARAMS_HEADER OR NOT EXISTS "${PIEZO_UIO_PARAMS_HEADER}")
  message(FATAL_ERROR "PIEZO_UIO_BUILD_C_API needs -DPIEZO_UIO_PARAMS_HEADER=<file from piezo-uio export-header>")
endif()
piezo_uio_add_c_api(piezo_uio_c HEADER "${PIEZO_UIO_PARAMS_HEADER}")
target_compile_options(piezo_uio_c PRIVATE -Wall -Wextra -Wpedantic -Werror)

add_executable(piezo_uio_replay replay.cpp)
target_link_libraries(piezo_uio_replay PRIVATE piezo_uio_c)
add_executable(piezo_uio_bench bench.cpp)
target_link_libraries(piezo_uio_bench PRIVATE piezo_uio_c)
