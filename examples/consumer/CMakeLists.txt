# The README's C++ example (main.cpp, the same text) as an outside project, as a controller build uses
# piezo_uio: find_package on the installed package, link the target, step the exported observer
# (piezo_uio::ExportedObserver: the same source for every model, paper's PI or an identified everett+creep).
#   piezo-uio export-header paper|MODEL.json -o <dir>/observer_params.hpp --scalar double
#   cmake -S examples/consumer -B <build> -DPIEZO_UIO_PARAMS_DIR=<dir> \
#         -DCMAKE_PREFIX_PATH=$(python -c "import piezo_uio; print(piezo_uio.get_cmake_dir())")
# (from a checkout: cmake --install <build> --prefix <prefix>, then -DCMAKE_PREFIX_PATH=<prefix>).
# Built by python_tests/test_packaging.py and tools/ci_extra.sh.
cmake_minimum_required(VERSION 3.18)
project(piezo_uio_consumer LANGUAGES CXX)

find_package(piezo_uio 0.1 REQUIRED)

set(PIEZO_UIO_PARAMS_DIR "${CMAKE_CURRENT_BINARY_DIR}" CACHE PATH
    "the folder of observer_params.hpp (piezo-uio export-header ... -o <folder>/observer_params.hpp)")
if(NOT EXISTS "${PIEZO_UIO_PARAMS_DIR}/observer_params.hpp")
  message(FATAL_ERROR "PIEZO_UIO_PARAMS_DIR: no observer_params.hpp in ${PIEZO_UIO_PARAMS_DIR} (make it with "
                      "piezo-uio export-header paper -o ${PIEZO_UIO_PARAMS_DIR}/observer_params.hpp --scalar double)")
endif()

add_executable(consumer main.cpp)
target_include_directories(consumer PRIVATE "${PIEZO_UIO_PARAMS_DIR}")
target_link_libraries(consumer PRIVATE piezo_uio::piezo_uio)
target_compile_options(consumer PRIVATE -Wall -Wextra -Werror -fno-exceptions -fno-rtti)
