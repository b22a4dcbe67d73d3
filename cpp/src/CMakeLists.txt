# The compiled parts for firmware: the C API built for one exported observer, the replay and
# the step benchmark. Enabled by -DPIEZO_UIO_BUILD_C_API=ON with
# -DPIEZO_UIO_PARAMS_HEADER=/path/observer_params.hpp (from `piezo-uio export-header`);
# -DPIEZO_UIO_C_DOUBLE=ON when that header was exported with --scalar double.
# The Cortex-M4F and qemu builds are made by tools/firmware_check.sh (cross compilers, not CMake).
set(PIEZO_UIO_PARAMS_HEADER "" CACHE FILEPATH "Parameter header written by piezo-uio export-header")
option(PIEZO_UIO_C_DOUBLE "The exported header uses --scalar double" OFF)
if(NOT PIEZO_UIO_PARAMS_HEADER OR NOT EXISTS "${PIEZO_UIO_PARAMS_HEADER}")
  message(FATAL_ERROR "PIEZO_UIO_BUILD_C_API needs -DPIEZO_UIO_PARAMS_HEADER=<file from piezo-uio export-header>")
endif()
get_filename_component(_params_dir "${PIEZO_UIO_PARAMS_HEADER}" DIRECTORY)
get_filename_component(_params_name "${PIEZO_UIO_PARAMS_HEADER}" NAME)

add_library(piezo_uio_c STATIC piezo_uio_c.cpp)
target_link_libraries(piezo_uio_c PUBLIC piezo_uio::piezo_uio)
target_include_directories(piezo_uio_c PUBLIC ${CMAKE_CURRENT_SOURCE_DIR} PRIVATE ${_params_dir})
target_compile_definitions(piezo_uio_c PRIVATE PIEZO_UIO_PARAMS_HEADER="${_params_name}"
  PUBLIC $<$<BOOL:${PIEZO_UIO_C_DOUBLE}>:PIEZO_UIO_DOUBLE>)
target_compile_options(piezo_uio_c PRIVATE -fno-exceptions -fno-rtti -Wall -Wextra -Wpedantic -Werror)

add_executable(piezo_uio_replay replay.cpp)
target_link_libraries(piezo_uio_replay PRIVATE piezo_uio_c)
add_executable(piezo_uio_bench bench.cpp)
target_link_libraries(piezo_uio_bench PRIVATE piezo_uio_c)
